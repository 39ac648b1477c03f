#include "pipeline/metrics.h"

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "io/check.h"

namespace sparsenvs {

double Psnr(const cv::Mat& a, const cv::Mat& b) {
  SNV_CHECK(a.size() == b.size() && a.type() == CV_32FC3 && b.type() == CV_32FC3);
  cv::Mat diff;
  cv::absdiff(a, b, diff);
  diff = diff.mul(diff);
  const cv::Scalar s = cv::mean(diff);
  const double mse = (s[0] + s[1] + s[2]) / 3;
  return -10 * std::log10(std::max(mse, 1e-20));
}

double Ssim(const cv::Mat& a, const cv::Mat& b) {
  SNV_CHECK(a.size() == b.size() && a.type() == CV_32FC3 && b.type() == CV_32FC3);
  constexpr double c1 = 0.01 * 0.01, c2 = 0.03 * 0.03;
  cv::Mat x, y;
  a.convertTo(x, CV_64FC3);
  b.convertTo(y, CV_64FC3);
  auto blur = [](const cv::Mat& m) {
    cv::Mat out;
    cv::GaussianBlur(m, out, cv::Size(11, 11), 1.5, 1.5, cv::BORDER_REFLECT);
    return out;
  };
  const cv::Mat mx = blur(x), my = blur(y);
  const cv::Mat vx = blur(x.mul(x)) - mx.mul(mx), vy = blur(y.mul(y)) - my.mul(my), cxy = blur(x.mul(y)) - mx.mul(my);
  // cv::Scalar::all: a bare double added to a 3-channel Mat would only reach the first channel.
  const cv::Scalar k1 = cv::Scalar::all(c1), k2 = cv::Scalar::all(c2);
  cv::Mat numerator = (2 * mx.mul(my) + k1).mul(2 * cxy + k2);
  cv::Mat denominator = (mx.mul(mx) + my.mul(my) + k1).mul(vx + vy + k2);
  cv::Mat map;
  cv::divide(numerator, denominator, map);
  const int pad = 5;
  if (map.rows <= 2 * pad || map.cols <= 2 * pad) return cv::mean(map)[0];
  const cv::Scalar s = cv::mean(map(cv::Rect(pad, pad, map.cols - 2 * pad, map.rows - 2 * pad)));
  return (s[0] + s[1] + s[2]) / 3;
}

}  // namespace sparsenvs
