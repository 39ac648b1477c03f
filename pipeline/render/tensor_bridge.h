#pragma once
// The one place where io's cameras and images become tensors for the model.
#include <torch/torch.h>

#include <opencv2/core.hpp>

#include "io/camera.h"
#include "model/network.h"
#include "model/renderer.h"

namespace sparsenvs {

// CV_32FC3 RGB [H,W] -> uint8 [3,H,W] (storage) and back to float [3,H,W] in [0,1].
torch::Tensor ImageToUint8(const cv::Mat& rgb);
torch::Tensor ToFloatImage(const torch::Tensor& uint8_image);
// float [3,H,W] or [H,W,3] in [0,1] -> CV_32FC3 RGB
cv::Mat TensorToImage(const torch::Tensor& image);

struct CameraTensors {
  torch::Tensor intrinsics;   // [3,3]
  torch::Tensor rotation;     // [3,3] cam_from_world
  torch::Tensor translation;  // [3]
};
CameraTensors ToTensors(const Camera& camera, const Rigid3& cam_from_world);

// Rays through pixel coordinates (u, v) (centres at +0.5) of a pinhole camera; direction has unit
// depth along the optical axis, so sample depth z is camera depth. pixels: [R,2] -> RayBatch.
RayBatch PixelRays(const CameraTensors& camera, const torch::Tensor& pixels, double near, double far);
// Every pixel centre in row-major order: [H*W,2].
torch::Tensor AllPixels(int width, int height);

}  // namespace sparsenvs
