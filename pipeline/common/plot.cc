#include "pipeline/common/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "io/atomic_file.h"
#include "io/check.h"

namespace sparsenvs {

std::vector<double> NiceTicks(double lo, double hi, int about) {
  if (!(hi > lo) || !std::isfinite(lo) || !std::isfinite(hi) || about < 1) return {};
  const double raw = (hi - lo) / about, magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  double step = magnitude;
  for (const double m : {2.0, 5.0, 10.0})  // the nearest of 1, 2, 5, 10 times the magnitude, on a log scale
    if (std::abs(std::log(m * magnitude / raw)) < std::abs(std::log(step / raw))) step = m * magnitude;
  std::vector<double> ticks;
  for (double k = std::ceil(lo / step - 1e-9); k * step <= hi + 1e-9 * step; ++k) ticks.push_back(k * step == 0 ? 0.0 : k * step);
  return ticks;
}

namespace {

const auto kFont = cv::FONT_HERSHEY_SIMPLEX;
const cv::Scalar kGrey(200, 200, 200), kBlack(0, 0, 0);
const cv::Scalar kColours[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44}, {40, 39, 214}, {189, 103, 148}, {75, 86, 140}};

bool Finite(const PlotSeries& s, size_t i) { return std::isfinite(s.x[i]) && std::isfinite(s.y[i]); }

// The data range with 5 % margins and where it lands on the canvas.
struct Frame {
  double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
  int width = 0, height = 0;
  static constexpr int left = 70, right = 20, top = 40, bottom = 50;
  cv::Point Pixel(double x, double y) const {
    return cv::Point(left + static_cast<int>((x - x0) / (x1 - x0) * (width - left - right)),
                     height - bottom - static_cast<int>((y - y0) / (y1 - y0) * (height - top - bottom)));
  }
};

Frame FrameOf(const std::vector<PlotSeries>& series, int width, int height) {
  Frame f;
  f.width = width, f.height = height;
  for (const auto& s : series)
    for (size_t i = 0; i < s.x.size(); ++i)
      if (Finite(s, i)) {
        f.x0 = std::min(f.x0, s.x[i]), f.x1 = std::max(f.x1, s.x[i]);
        f.y0 = std::min(f.y0, s.y[i]), f.y1 = std::max(f.y1, s.y[i]);
      }
  if (!std::isfinite(f.x0)) f.x0 = 0, f.x1 = 1, f.y0 = 0, f.y1 = 1;
  if (f.x1 - f.x0 < 1e-12) f.x1 = f.x0 + 1;
  if (f.y1 - f.y0 < 1e-12) f.y1 = f.y0 + 1;
  const double xm = 0.05 * (f.x1 - f.x0), ym = 0.05 * (f.y1 - f.y0);  // no point drawn on the frame
  f.x0 -= xm, f.x1 += xm;
  f.y0 -= ym, f.y1 += ym;
  return f;
}

// The corner of the plot where a box of `legend` hides the fewest markers (points-only series),
// then the fewest line vertices (top right when several tie); *hidden_markers gets the markers it hides.
cv::Rect LegendCorner(const Frame& f, const std::vector<PlotSeries>& series, cv::Size legend, int* hidden_markers) {
  const int near_x = f.left + 6, far_x = f.width - f.right - legend.width - 6;
  const int near_y = f.top + 6, far_y = f.height - f.bottom - legend.height - 6;
  cv::Rect box;
  std::pair<int, int> least{-1, -1};
  for (const cv::Point corner : {cv::Point(far_x, near_y), cv::Point(near_x, near_y), cv::Point(far_x, far_y), cv::Point(near_x, far_y)}) {
    const cv::Rect covered(corner - cv::Point(4, 4), legend + cv::Size(8, 8));  // with a marker's radius
    std::pair<int, int> hidden{0, 0};
    for (const auto& s : series)
      for (size_t i = 0; i < s.x.size(); ++i)
        if (Finite(s, i) && covered.contains(f.Pixel(s.x[i], s.y[i]))) ++(s.points_only ? hidden.first : hidden.second);
    if (least.first < 0 || hidden < least) least = hidden, box = cv::Rect(corner, legend);
  }
  *hidden_markers = least.first;
  return box;
}

// Where the legend goes. Where every corner hides a marker (a dense line fills the plot), the y
// range grows upwards (f->y1) until a band above the data holds it.
cv::Rect PlaceLegend(const std::vector<PlotSeries>& series, Frame* f) {
  int legend_width = 0, baseline = 0;
  for (const auto& s : series) legend_width = std::max(legend_width, cv::getTextSize(s.label, kFont, 0.45, 1, &baseline).width);
  const cv::Size legend(legend_width + 10, 18 * static_cast<int>(series.size()) + 6);
  int hidden_markers = 0;
  cv::Rect box = LegendCorner(*f, series, legend, &hidden_markers);
  if (hidden_markers > 0) {
    // The old top y1 maps to the pixel just below the band: (y1' - y1) / (y1' - y0) = r.
    const double r = std::min(0.5, (legend.height + 12.0) / (f->height - f->top - f->bottom));
    f->y1 = (f->y1 - r * f->y0) / (1 - r);
    box = LegendCorner(*f, series, legend, &hidden_markers);
  }
  return box;
}

// Text placed by its width, kept inside the canvas: align 0.5 centres it on `at`, 1 ends it there.
void Text(cv::Mat& canvas, const std::string& s, cv::Point at, double align, double scale, int line = cv::LINE_8) {
  int baseline = 0;
  const int w = cv::getTextSize(s, kFont, scale, 1, &baseline).width;
  at.x = std::clamp(at.x - static_cast<int>(align * w), 2, std::max(2, canvas.cols - w - 2));
  cv::putText(canvas, s, at, kFont, scale, kBlack, 1, line);
}

// Grid, ticks (a label centred under each x tick, right-aligned beside each y tick), frame, title
// centred above the plot and the axis labels.
void DrawAxes(cv::Mat& canvas, const Frame& f, const std::string& title, const std::string& x_label, const std::string& y_label) {
  char label[32];
  for (const double x : NiceTicks(f.x0, f.x1)) {
    cv::line(canvas, f.Pixel(x, f.y0), f.Pixel(x, f.y1), kGrey);
    std::snprintf(label, sizeof(label), "%.6g", x);
    Text(canvas, label, f.Pixel(x, f.y0) + cv::Point(0, 20), 0.5, 0.4);
  }
  for (const double y : NiceTicks(f.y0, f.y1)) {
    cv::line(canvas, f.Pixel(f.x0, y), f.Pixel(f.x1, y), kGrey);
    std::snprintf(label, sizeof(label), "%.6g", y);
    Text(canvas, label, f.Pixel(f.x0, y) + cv::Point(-6, 5), 1.0, 0.4);
  }
  cv::rectangle(canvas, f.Pixel(f.x0, f.y1), f.Pixel(f.x1, f.y0), kBlack);
  const int middle = f.left + (f.width - f.left - f.right) / 2;
  Text(canvas, title, cv::Point(middle, 22), 0.5, 0.6, cv::LINE_AA);
  Text(canvas, x_label, cv::Point(middle, f.height - 10), 0.5, 0.5, cv::LINE_AA);
  Text(canvas, y_label, cv::Point(5, f.top - 8), 0.0, 0.45, cv::LINE_AA);
}

void DrawSeries(cv::Mat& canvas, const Frame& f, const std::vector<PlotSeries>& series) {
  for (size_t k = 0; k < series.size(); ++k) {
    const auto& s = series[k];
    const cv::Scalar colour = kColours[k % 6];
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!Finite(s, i)) continue;
      if (s.points_only) cv::circle(canvas, f.Pixel(s.x[i], s.y[i]), 4, colour, cv::FILLED, cv::LINE_AA);
      else if (i > 0 && Finite(s, i - 1)) cv::line(canvas, f.Pixel(s.x[i - 1], s.y[i - 1]), f.Pixel(s.x[i], s.y[i]), colour, 2, cv::LINE_AA);
    }
  }
}

// On a white box, drawn last so that no line runs through its labels.
void DrawLegend(cv::Mat& canvas, const cv::Rect& box, const std::vector<PlotSeries>& series) {
  cv::rectangle(canvas, box, cv::Scalar(255, 255, 255), cv::FILLED);
  cv::rectangle(canvas, box, kGrey);
  for (size_t k = 0; k < series.size(); ++k)
    cv::putText(canvas, series[k].label, box.tl() + cv::Point(5, 17 + 18 * static_cast<int>(k)), kFont, 0.45, kColours[k % 6], 1, cv::LINE_AA);
}

}  // namespace

void PlotToPng(const std::filesystem::path& path, const std::string& title, const std::string& x_label, const std::string& y_label,
               const std::vector<PlotSeries>& series, int width, int height) {
  Frame frame = FrameOf(series, width, height);
  const cv::Rect legend = series.empty() ? cv::Rect() : PlaceLegend(series, &frame);
  cv::Mat canvas(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  DrawAxes(canvas, frame, title, x_label, y_label);
  DrawSeries(canvas, frame, series);
  if (!series.empty()) DrawLegend(canvas, legend, series);
  std::vector<uchar> png;
  if (!cv::imencode(".png", canvas, png)) throw Error(Msg() << path.string() << ": cannot encode plot");
  WriteFileAtomic(path, std::string(png.begin(), png.end()));
}

}  // namespace sparsenvs
