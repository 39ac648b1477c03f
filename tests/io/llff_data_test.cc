// Conventions checked on fern (../shared/data/llff/fern) against facts independent of our code.
#include <gtest/gtest.h>

#include "io/atomic_file.h"
#include "io/llff.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

TEST(FernTest, PosesBoundsToInternalAndBackIsBitExact) {
  SPARSENVS_REQUIRE_DATA("llff/fern/poses_bounds.npy");
  const auto path = testing::DataDir() / "llff/fern/poses_bounds.npy";
  const auto rows = ReadPosesBounds(path);
  ASSERT_EQ(rows.size(), 20u);
  std::vector<LlffRow> again;
  for (const LlffRow& row : rows) {
    Camera camera;
    Rigid3 pose;
    CameraFromLlff(row.block, &camera, &pose);
    again.push_back({LlffFromCamera(camera, pose), row.near, row.far});
  }
  EXPECT_EQ(SerializeNpy(NpyFromPosesBounds(again)), ReadFile(path));
}

TEST(FernTest, CamerasAreForwardFacingAndNearIsInFrontOfEveryCamera) {
  SPARSENVS_REQUIRE_DATA("llff/fern");
  const Scene scene = LoadLlffScene(testing::DataDir() / "llff/fern", 8);
  ASSERT_EQ(scene.views.size(), 20u);
  EXPECT_EQ(scene.kind, SceneKind::kForwardFacing);
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& v : scene.views) mean += v.cam_from_world.ViewDirection();
  mean.normalize();
  for (const auto& v : scene.views) {
    // A hand-held forward-facing capture: every axis within 15 degrees of the mean.
    EXPECT_GT(v.cam_from_world.ViewDirection().dot(mean), std::cos(15 * M_PI / 180)) << v.name;
    EXPECT_EQ(v.camera.width, 504);
    EXPECT_EQ(v.camera.height, 378);
    EXPECT_NEAR(v.camera.fx, v.source_camera.fx / 8, 1e-12);  // images_8 of 4032 x 3024
  }
  // The point at depth `near` on each camera's axis is in front of every camera: with a flipped
  // axis convention these points would fall behind the other cameras.
  for (const auto& a : scene.views) {
    const Eigen::Vector3d near_point = a.cam_from_world.centre + a.near * a.cam_from_world.ViewDirection();
    for (const auto& b : scene.views) {
      const Eigen::Vector3d in_b = b.cam_from_world * near_point;
      EXPECT_GT(in_b.z(), 0.5 * b.near) << a.name << " seen from " << b.name;
      // ... and inside b's image: the cameras share one view of the scene.
      const Eigen::Vector2d px = b.camera.Project(in_b);
      EXPECT_TRUE(px.x() > 0 && px.x() < 504 && px.y() > 0 && px.y() < 378) << a.name << " in " << b.name;
    }
  }
  EXPECT_EQ(scene.Split("test").size(), 3u);  // 0, 8, 16
}

}  // namespace
}  // namespace sparsenvs
