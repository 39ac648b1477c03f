#include "pipeline/render_image.h"

#include <algorithm>
#include <cstring>
#include <opencv2/imgproc.hpp>

namespace sparsenvs {

RenderedImage RenderImage(Network& network, const SourceViews& sources, const CameraTensors& camera, int width, int height, double near,
                          double far, const RenderOptions& options, int chunk_rays, const std::function<void(double)>& progress) {
  torch::NoGradGuard no_grad;
  const torch::Tensor pixels = AllPixels(width, height);
  const int64_t total = pixels.size(0);
  torch::Tensor rgb = torch::empty({total, 3}), depth = torch::empty({total}), opacity = torch::empty({total});
  double samples = 0;
  for (int64_t start = 0; start < total; start += chunk_rays) {
    const int64_t n = std::min<int64_t>(chunk_rays, total - start);
    const RenderOutput out = RenderRays(network, sources, PixelRays(camera, pixels.narrow(0, start, n), near, far), options);
    const CompositeOutput& best = out.best();
    samples += out.samples_per_ray * static_cast<double>(n);
    rgb.narrow(0, start, n).copy_(best.rgb.clamp(0, 1));
    depth.narrow(0, start, n).copy_(best.depth);
    opacity.narrow(0, start, n).copy_(best.opacity);
    if (progress) progress(static_cast<double>(start + n) / static_cast<double>(total));
  }
  RenderedImage image;
  image.samples_per_ray = samples / static_cast<double>(total);
  image.rgb = TensorToImage(rgb.view({height, width, 3}));
  image.depth = cv::Mat(height, width, CV_32F);
  image.opacity = cv::Mat(height, width, CV_32F);
  std::memcpy(image.depth.data, depth.contiguous().data_ptr<float>(), total * sizeof(float));
  std::memcpy(image.opacity.data, opacity.contiguous().data_ptr<float>(), total * sizeof(float));
  return image;
}

cv::Mat ColouriseDepth(const cv::Mat& depth, double near, double far) {
  cv::Mat inverse(depth.size(), CV_8U);
  depth.forEach<float>([&](const float& d, const int* pos) {
    const double t = d > 0 ? (1.0 / d - 1.0 / far) / (1.0 / near - 1.0 / far) : 0.0;
    inverse.at<uint8_t>(pos[0], pos[1]) = static_cast<uint8_t>(std::clamp(t, 0.0, 1.0) * 255);
  });
  cv::Mat bgr, rgb;
  cv::applyColorMap(inverse, bgr, cv::COLORMAP_TURBO);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  rgb.convertTo(rgb, CV_32FC3, 1.0 / 255);
  return rgb;
}

}  // namespace sparsenvs
