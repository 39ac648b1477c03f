// Blender conventions checked on lego (../shared/data/blender/lego): every camera looks at the
// object at the world origin.
#include <gtest/gtest.h>

#include "io/transforms_json.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

TEST(LegoTest, EveryCameraProjectsTheOriginNearTheImageCentre) {
  SPARSENVS_REQUIRE_DATA("blender/lego/transforms_train.json");
  const Scene scene = LoadBlenderScene(testing::DataDir() / "blender/lego", 400);
  EXPECT_EQ(scene.Split("train").size(), 100u);
  EXPECT_EQ(scene.Split("test").size(), 25u);
  for (const SceneView& v : scene.views) {
    const Eigen::Vector3d origin = v.cam_from_world * Eigen::Vector3d::Zero();
    ASSERT_GT(origin.z(), 0) << v.name << ": the origin is behind the camera";
    EXPECT_GT(origin.z(), v.near) << v.name;
    EXPECT_LT(origin.z(), v.far) << v.name;
    const Eigen::Vector2d px = v.camera.Project(origin);
    EXPECT_LT(std::abs(px.x() - 200), 40) << v.name;  // within 10 % of the 400 px image
    EXPECT_LT(std::abs(px.y() - 200), 40) << v.name;
  }
}

}  // namespace
}  // namespace sparsenvs
