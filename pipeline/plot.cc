#include "pipeline/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "io/atomic_file.h"
#include "io/check.h"

namespace sparsenvs {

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
  const double ym = 0.05 * (y1 - y0);
  y0 -= ym, y1 += ym;
  const int left = 70, right = 20, top = 40, bottom = 50;
  cv::Mat canvas(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  auto px = [&](double x, double y) {
    return cv::Point(left + static_cast<int>((x - x0) / (x1 - x0) * (width - left - right)),
                     height - bottom - static_cast<int>((y - y0) / (y1 - y0) * (height - top - bottom)));
  };
  const cv::Scalar grey(200, 200, 200), black(0, 0, 0);
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  for (int i = 0; i <= 5; ++i) {
    const double x = x0 + (x1 - x0) * i / 5, y = y0 + (y1 - y0) * i / 5;
    cv::line(canvas, px(x, y0), px(x, y1), grey);
    cv::line(canvas, px(x0, y), px(x1, y), grey);
    char label[32];
    std::snprintf(label, sizeof(label), "%.4g", x);
    cv::putText(canvas, label, px(x, y0) + cv::Point(-20, 20), font, 0.4, black);
    std::snprintf(label, sizeof(label), "%.4g", y);
    cv::putText(canvas, label, px(x0, y) + cv::Point(-65, 5), font, 0.4, black);
  }
  cv::rectangle(canvas, px(x0, y1), px(x1, y0), black);
  cv::putText(canvas, title, cv::Point(left, 25), font, 0.6, black, 1, cv::LINE_AA);
  cv::putText(canvas, x_label, cv::Point(width / 2 - 40, height - 10), font, 0.5, black, 1, cv::LINE_AA);
  cv::putText(canvas, y_label, cv::Point(5, top - 10), font, 0.45, black, 1, cv::LINE_AA);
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
    cv::putText(canvas, s.label, cv::Point(width - right - 220, top + 20 + 18 * static_cast<int>(k)), font, 0.45, colour, 1, cv::LINE_AA);
  }
  std::vector<uchar> png;
  if (!cv::imencode(".png", canvas, png)) throw Error(Msg() << path.string() << ": cannot encode plot");
  WriteFileAtomic(path, std::string(png.begin(), png.end()));
}

}  // namespace sparsenvs
