#pragma once
// Image quality metrics as docs/design.md §3 defines them.
#include <opencv2/core.hpp>

namespace sparsenvs {

// Both CV_32FC3 RGB in [0,1], same size.
double Psnr(const cv::Mat& a, const cv::Mat& b);
// SSIM with an 11 x 11 Gaussian window (sigma 1.5), K1 = 0.01, K2 = 0.03, data range 1, population
// covariances, symmetric (reflect) borders, the mean taken over the image minus a 5-pixel border
// and over channels: the settings of skimage's structural_similarity(gaussian_weights=True,
// sigma=1.5, use_sample_covariance=False, data_range=1).
double Ssim(const cv::Mat& a, const cv::Mat& b);

}  // namespace sparsenvs
