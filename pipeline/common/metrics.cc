#include "pipeline/common/metrics.h"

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
  constexpr int pad = 5;
  auto blur = [](const cv::Mat& m) {
    cv::Mat out;
    cv::GaussianBlur(m, out, cv::Size(11, 11), 1.5, 1.5, cv::BORDER_REFLECT);
    return out;
  };
  // One channel at a time: OpenCV's matrix expressions are only well defined on single channels.
  std::vector<cv::Mat> xs, ys;
  cv::split(a, xs);
  cv::split(b, ys);
  double total = 0;
  for (int c = 0; c < 3; ++c) {
    cv::Mat x, y;
    xs[c].convertTo(x, CV_64F);
    ys[c].convertTo(y, CV_64F);
    const cv::Mat mx = blur(x), my = blur(y);
    const cv::Mat vx = blur(x.mul(x)) - mx.mul(mx), vy = blur(y.mul(y)) - my.mul(my), cxy = blur(x.mul(y)) - mx.mul(my);
    const cv::Mat numerator = (2 * mx.mul(my) + c1).mul(2 * cxy + c2);
    const cv::Mat denominator = (mx.mul(mx) + my.mul(my) + c1).mul(vx + vy + c2);
    cv::Mat map;
    cv::divide(numerator, denominator, map);
    const bool croppable = map.rows > 2 * pad && map.cols > 2 * pad;
    total += cv::mean(croppable ? map(cv::Rect(pad, pad, map.cols - 2 * pad, map.rows - 2 * pad)) : map)[0];
  }
  return total / 3;
}

}  // namespace sparsenvs
