#include "pipeline/render/tensor_bridge.h"

#include "io/check.h"

namespace sparsenvs {

torch::Tensor ImageToUint8(const cv::Mat& rgb) {
  SNV_CHECK_EQ(rgb.type(), CV_32FC3);
  cv::Mat bytes;
  rgb.convertTo(bytes, CV_8UC3, 255.0);
  return torch::from_blob(bytes.data, {bytes.rows, bytes.cols, 3}, torch::kUInt8).permute({2, 0, 1}).clone();
}

torch::Tensor ToFloatImage(const torch::Tensor& uint8_image) { return uint8_image.to(torch::kFloat32) / 255.0f; }

cv::Mat TensorToImage(const torch::Tensor& image) {
  torch::Tensor hwc = image.dim() == 3 && image.size(0) == 3 && image.size(2) != 3 ? image.permute({1, 2, 0}) : image;
  hwc = hwc.to(torch::kFloat32).contiguous();
  cv::Mat out(static_cast<int>(hwc.size(0)), static_cast<int>(hwc.size(1)), CV_32FC3);
  std::memcpy(out.data, hwc.data_ptr<float>(), hwc.numel() * sizeof(float));
  return out;
}

CameraTensors ToTensors(const Camera& camera, const Rigid3& cam_from_world) {
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  CameraTensors t;
  const Eigen::Matrix3d k = camera.K();
  const Eigen::Vector3d translation = cam_from_world.translation();
  t.intrinsics = torch::empty({3, 3}, f64);
  t.rotation = torch::empty({3, 3}, f64);
  t.translation = torch::empty({3}, f64);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      t.intrinsics[r][c] = k(r, c);
      t.rotation[r][c] = cam_from_world.rotation(r, c);
    }
    t.translation[r] = translation(r);
  }
  t.intrinsics = t.intrinsics.to(torch::kFloat32);
  t.rotation = t.rotation.to(torch::kFloat32);
  t.translation = t.translation.to(torch::kFloat32);
  return t;
}

RayBatch PixelRays(const CameraTensors& camera, const torch::Tensor& pixels, double near, double far) {
  const int64_t r = pixels.size(0);
  const torch::Tensor homogeneous = torch::cat({pixels, torch::ones({r, 1}, pixels.options())}, 1);
  const torch::Tensor in_cam = torch::matmul(homogeneous, torch::inverse(camera.intrinsics).t());  // z = 1
  RayBatch rays;
  rays.directions = torch::matmul(in_cam, camera.rotation);  // R^T d for row vectors
  rays.origins = (-torch::matmul(camera.rotation.t(), camera.translation)).expand({r, 3}).contiguous();
  rays.near = torch::full({r}, near, pixels.options());
  rays.far = torch::full({r}, far, pixels.options());
  return rays;
}

torch::Tensor AllPixels(int width, int height) {
  const torch::Tensor v = torch::arange(height, torch::kFloat32).view({height, 1}).expand({height, width}) + 0.5;
  const torch::Tensor u = torch::arange(width, torch::kFloat32).view({1, width}).expand({height, width}) + 0.5;
  return torch::stack({u, v}, -1).view({-1, 2});
}

}  // namespace sparsenvs
