// Where io's cameras and images become tensors: images round-trip through their uint8 storage,
// and a pixel's ray, walked to the depth of a known point, reaches that point.
#include "pipeline/render/tensor_bridge.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

namespace sparsenvs {
namespace {

TEST(TensorBridgeTest, ImagesRoundTripThroughTheirUint8Storage) {
  cv::Mat rgb(5, 7, CV_32FC3);
  cv::randu(rgb, 0.0, 1.0);
  rgb.at<cv::Vec3f>(0, 0) = {0, 0.5f, 1};
  const torch::Tensor stored = ImageToUint8(rgb);
  ASSERT_EQ(stored.sizes(), (std::vector<int64_t>{3, 5, 7}));
  EXPECT_EQ(stored.dtype(), torch::kUInt8);
  // Channel c of pixel (row 0, column 0) is the Mat's channel c: no BGR swap on the way.
  EXPECT_EQ(stored[0][0][0].item<int>(), 0);
  EXPECT_EQ(stored[2][0][0].item<int>(), 255);
  const cv::Mat back = TensorToImage(ToFloatImage(stored));
  ASSERT_EQ(back.type(), CV_32FC3);
  ASSERT_EQ(back.size(), rgb.size());
  double worst = 0;
  cv::minMaxLoc(cv::Mat(cv::abs(back - rgb)).reshape(1), nullptr, &worst);
  EXPECT_LE(worst, 0.5 / 255 + 1e-6);  // rounded to the nearest of 256 levels
  // [H,W,3] is read as well as [3,H,W].
  const cv::Mat hwc = TensorToImage(ToFloatImage(stored).permute({1, 2, 0}));
  cv::minMaxLoc(cv::Mat(cv::abs(hwc - back)).reshape(1), nullptr, &worst);
  EXPECT_EQ(worst, 0);
}

TEST(TensorBridgeTest, APixelsRayReachesThePointThatProjectsToIt) {
  Camera camera;
  camera.width = 64, camera.height = 48, camera.fx = 50, camera.fy = 55, camera.cx = 31, camera.cy = 25;
  Rigid3 pose;
  pose.rotation = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  pose.centre = {0.5, -1, 2};
  const CameraTensors tensors = ToTensors(camera, pose);
  const std::vector<Eigen::Vector3d> points = {{0.2, -0.7, 6}, {1.5, 0.3, 4}, {-1, -2, 5}};
  torch::Tensor pixels = torch::empty({3, 2});
  std::vector<double> depths;
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d in_cam = pose * points[i];
    ASSERT_GT(in_cam.z(), 0);
    const Eigen::Vector2d p = camera.Project(in_cam);
    pixels[i][0] = p.x(), pixels[i][1] = p.y();
    depths.push_back(in_cam.z());
  }
  const RayBatch rays = PixelRays(tensors, pixels, 0.5, 9);
  for (int i = 0; i < 3; ++i) {
    const torch::Tensor reached = rays.origins[i] + depths[i] * rays.directions[i];
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(reached[k].item<double>(), points[i][k], 1e-4) << i;
    // Unit depth along the optical axis: the direction's component along the view axis is 1.
    const Eigen::Vector3d axis = pose.ViewDirection();
    const double along = rays.directions[i][0].item<double>() * axis.x() + rays.directions[i][1].item<double>() * axis.y() +
                         rays.directions[i][2].item<double>() * axis.z();
    EXPECT_NEAR(along, 1, 1e-5);
  }
  EXPECT_FLOAT_EQ(rays.near[0].item<float>(), 0.5f);
  EXPECT_FLOAT_EQ(rays.far[2].item<float>(), 9.f);
}

TEST(TensorBridgeTest, AllPixelsAreTheCentresInRowMajorOrder) {
  const torch::Tensor p = AllPixels(4, 3);
  ASSERT_EQ(p.sizes(), (std::vector<int64_t>{12, 2}));
  EXPECT_FLOAT_EQ(p[0][0].item<float>(), 0.5f);
  EXPECT_FLOAT_EQ(p[0][1].item<float>(), 0.5f);
  EXPECT_FLOAT_EQ(p[1][0].item<float>(), 1.5f);  // along the row first
  EXPECT_FLOAT_EQ(p[4][1].item<float>(), 1.5f);  // the second row
  EXPECT_FLOAT_EQ(p[11][0].item<float>(), 3.5f);
  EXPECT_FLOAT_EQ(p[11][1].item<float>(), 2.5f);
}

}  // namespace
}  // namespace sparsenvs
