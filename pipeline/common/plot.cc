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

void PlotToPng(const std::filesystem::path& path, const std::string& title, const std::string& x_label, const std::string& y_label,
               const std::vector<PlotSeries>& series, int width, int height) {
  double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
  for (const auto& s : series)
    for (size_t i = 0; i < s.x.size(); ++i)
      if (std::isfinite(s.x[i]) && std::isfinite(s.y[i])) {
        x0 = std::min(x0, s.x[i]), x1 = std::max(x1, s.x[i]);
        y0 = std::min(y0, s.y[i]), y1 = std::max(y1, s.y[i]);
      }
  if (!std::isfinite(x0)) x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  if (x1 - x0 < 1e-12) x1 = x0 + 1;
  if (y1 - y0 < 1e-12) y1 = y0 + 1;
  const double xm = 0.05 * (x1 - x0), ym = 0.05 * (y1 - y0);  // no point drawn on the frame
  x0 -= xm, x1 += xm;
  y0 -= ym, y1 += ym;
  const int left = 70, right = 20, top = 40, bottom = 50;
  cv::Mat canvas(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  auto px = [&](double x, double y) {
    return cv::Point(left + static_cast<int>((x - x0) / (x1 - x0) * (width - left - right)),
                     height - bottom - static_cast<int>((y - y0) / (y1 - y0) * (height - top - bottom)));
  };
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  // The legend goes in the corner of the plot that hides the fewest markers (points-only series),
  // then the fewest line vertices (top right when several tie). Where every corner hides a marker
  // (a dense line fills the plot), the y range grows upwards until a band above the data holds it.
  int legend_width = 0, legend_baseline = 0;
  for (const auto& s : series) legend_width = std::max(legend_width, cv::getTextSize(s.label, font, 0.45, 1, &legend_baseline).width);
  const cv::Size legend(legend_width + 10, 18 * static_cast<int>(series.size()) + 6);
  auto place_legend = [&](int* hidden_markers) {
    const int near_x = left + 6, far_x = width - right - legend.width - 6, near_y = top + 6, far_y = height - bottom - legend.height - 6;
    cv::Rect box;
    std::pair<int, int> least{-1, -1};
    for (const cv::Point corner : {cv::Point(far_x, near_y), cv::Point(near_x, near_y), cv::Point(far_x, far_y), cv::Point(near_x, far_y)}) {
      const cv::Rect covered(corner - cv::Point(4, 4), legend + cv::Size(8, 8));  // with a marker's radius
      std::pair<int, int> hidden{0, 0};
      for (const auto& s : series)
        for (size_t i = 0; i < s.x.size(); ++i)
          if (std::isfinite(s.x[i]) && std::isfinite(s.y[i]) && covered.contains(px(s.x[i], s.y[i])))
            ++(s.points_only ? hidden.first : hidden.second);
      if (least.first < 0 || hidden < least) least = hidden, box = cv::Rect(corner, legend);
    }
    *hidden_markers = least.first;
    return box;
  };
  int hidden_markers = 0;
  cv::Rect legend_box = series.empty() ? cv::Rect() : place_legend(&hidden_markers);
  if (hidden_markers > 0) {
    // The old top y1 maps to the pixel just below the band: (y1' - y1) / (y1' - y0) = r.
    const double r = std::min(0.5, (legend.height + 12.0) / (height - top - bottom));
    y1 = (y1 - r * y0) / (1 - r);
    legend_box = place_legend(&hidden_markers);
  }
  const cv::Scalar grey(200, 200, 200), black(0, 0, 0);
  // Text placed by its width, kept inside the canvas: a tick label centred under its tick (x) or
  // right-aligned beside it (y), the title centred above the plot.
  auto text = [&](const std::string& s, cv::Point at, double align, double scale, int line = cv::LINE_8) {
    int baseline = 0;
    const int w = cv::getTextSize(s, font, scale, 1, &baseline).width;
    at.x = std::clamp(at.x - static_cast<int>(align * w), 2, std::max(2, width - w - 2));
    cv::putText(canvas, s, at, font, scale, black, 1, line);
  };
  char label[32];
  for (const double x : NiceTicks(x0, x1)) {
    cv::line(canvas, px(x, y0), px(x, y1), grey);
    std::snprintf(label, sizeof(label), "%.6g", x);
    text(label, px(x, y0) + cv::Point(0, 20), 0.5, 0.4);
  }
  for (const double y : NiceTicks(y0, y1)) {
    cv::line(canvas, px(x0, y), px(x1, y), grey);
    std::snprintf(label, sizeof(label), "%.6g", y);
    text(label, px(x0, y) + cv::Point(-6, 5), 1.0, 0.4);
  }
  cv::rectangle(canvas, px(x0, y1), px(x1, y0), black);
  text(title, cv::Point(left + (width - left - right) / 2, 22), 0.5, 0.6, cv::LINE_AA);
  text(x_label, cv::Point(left + (width - left - right) / 2, height - 10), 0.5, 0.5, cv::LINE_AA);
  text(y_label, cv::Point(5, top - 8), 0.0, 0.45, cv::LINE_AA);
  const cv::Scalar colours[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44}, {40, 39, 214}, {189, 103, 148}, {75, 86, 140}};
  for (size_t k = 0; k < series.size(); ++k) {
    const auto& s = series[k];
    const cv::Scalar colour = colours[k % 6];
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      if (s.points_only) cv::circle(canvas, px(s.x[i], s.y[i]), 4, colour, cv::FILLED, cv::LINE_AA);
      else if (i > 0 && std::isfinite(s.x[i - 1]) && std::isfinite(s.y[i - 1]))
        cv::line(canvas, px(s.x[i - 1], s.y[i - 1]), px(s.x[i], s.y[i]), colour, 2, cv::LINE_AA);
    }
  }
  // The legend last, on a white box, so that no line runs through its labels.
  if (!series.empty()) {
    const cv::Rect box = legend_box;
    const cv::Point corner = box.tl();
    cv::rectangle(canvas, box, cv::Scalar(255, 255, 255), cv::FILLED);
    cv::rectangle(canvas, box, grey);
    for (size_t k = 0; k < series.size(); ++k)
      cv::putText(canvas, series[k].label, corner + cv::Point(5, 17 + 18 * static_cast<int>(k)), font, 0.45, colours[k % 6], 1, cv::LINE_AA);
  }
  std::vector<uchar> png;
  if (!cv::imencode(".png", canvas, png)) throw Error(Msg() << path.string() << ": cannot encode plot");
  WriteFileAtomic(path, std::string(png.begin(), png.end()));
}

}  // namespace sparsenvs
