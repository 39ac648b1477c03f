// PSNR and SSIM against closed forms and an independent, loop-by-loop SSIM in double precision.
#include "pipeline/common/metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace sparsenvs {
namespace {

// skimage-style SSIM written out directly: Gaussian weights (sigma 1.5, 11 taps) normalised to
// sum 1, borders by symmetric reflection (d c b a | a b c d), population statistics, mean over
// the image without a 5-pixel border and over channels.
double ReferenceSsim(const cv::Mat& a, const cv::Mat& b) {
  double g[11], total = 0;
  for (int i = 0; i < 11; ++i) total += g[i] = std::exp(-0.5 * (i - 5) * (i - 5) / (1.5 * 1.5));
  for (double& w : g) w /= total;
  auto reflect = [](int i, int n) { return i < 0 ? -i - 1 : i >= n ? 2 * n - i - 1 : i; };
  double sum = 0;
  int count = 0;
  for (int c = 0; c < 3; ++c)
    for (int y = 5; y < a.rows - 5; ++y)
      for (int x = 5; x < a.cols - 5; ++x) {
        double mx = 0, my = 0, xx = 0, yy = 0, xy = 0;
        for (int dy = -5; dy <= 5; ++dy)
          for (int dx = -5; dx <= 5; ++dx) {
            const double w = g[dy + 5] * g[dx + 5];
            const int yy_ = reflect(y + dy, a.rows), xx_ = reflect(x + dx, a.cols);
            const double p = a.at<cv::Vec3f>(yy_, xx_)[c], q = b.at<cv::Vec3f>(yy_, xx_)[c];
            mx += w * p, my += w * q, xx += w * p * p, yy += w * q * q, xy += w * p * q;
          }
        const double vx = xx - mx * mx, vy = yy - my * my, cxy = xy - mx * my, c1 = 1e-4, c2 = 9e-4;
        sum += (2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2));
        ++count;
      }
  return sum / count;
}

cv::Mat RandomImage(int w, int h, unsigned seed, double noise, const cv::Mat& base = cv::Mat()) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0, static_cast<float>(noise));
  cv::Mat m(h, w, CV_32FC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        const float v = base.empty() ? 0.5f + 0.4f * std::sin(0.3f * x + 0.2f * y + c) : base.at<cv::Vec3f>(y, x)[c];
        m.at<cv::Vec3f>(y, x)[c] = std::clamp(v + n(rng), 0.f, 1.f);
      }
  return m;
}

TEST(MetricsTest, PsnrOfAConstantOffset) {
  const cv::Mat a(20, 30, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5)), b(20, 30, CV_32FC3, cv::Scalar(0.6, 0.6, 0.6));
  EXPECT_NEAR(Psnr(a, b), 20.0, 1e-4);  // MSE 0.01
}

TEST(MetricsTest, SsimMatchesAnIndependentImplementation) {
  const cv::Mat clean = RandomImage(37, 29, 1, 0.0);
  for (double noise : {0.01, 0.05, 0.2}) {
    const cv::Mat noisy = RandomImage(37, 29, 2, noise, clean);
    EXPECT_NEAR(Ssim(clean, noisy), ReferenceSsim(clean, noisy), 1e-6) << noise;
  }
  EXPECT_NEAR(Ssim(clean, clean), 1.0, 1e-9);
  EXPECT_LT(Ssim(clean, RandomImage(37, 29, 3, 0.2, clean)), Ssim(clean, RandomImage(37, 29, 3, 0.05, clean)));
}

}  // namespace
}  // namespace sparsenvs
