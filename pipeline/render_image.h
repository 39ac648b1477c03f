#pragma once
// Whole images from the network, in chunks of rays (source features computed once by the caller).
#include <functional>
#include <opencv2/core.hpp>

#include "model/renderer.h"
#include "pipeline/tensor_bridge.h"

namespace sparsenvs {

struct RenderedImage {
  cv::Mat rgb;      // CV_32FC3 RGB
  cv::Mat depth;    // CV_32F expected depth
  cv::Mat opacity;  // CV_32F
  double samples_per_ray = 0;  // samples the network fused per ray, averaged over the image
};

RenderedImage RenderImage(Network& network, const SourceViews& sources, const CameraTensors& camera, int width, int height, double near,
                          double far, const RenderOptions& options, int chunk_rays,
                          const std::function<void(double)>& progress = {});

// Depth as a colour image (turbo map of inverse depth between near and far), CV_32FC3 RGB.
cv::Mat ColouriseDepth(const cv::Mat& depth, double near, double far);

}  // namespace sparsenvs
