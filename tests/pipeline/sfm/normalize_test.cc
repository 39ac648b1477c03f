// normalize: near and far bounds from the points each photo sees, and the registered photos' bounds.
#include "pipeline/sfm/normalize.h"

#include <gtest/gtest.h>
#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include "io/atomic_file.h"
#include "io/camera.h"
#include "io/colmap_model.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/scene.h"
#include "io/workspace.h"
#include "pipeline/sfm/pose_error.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

// A held-out photo registered into the model observes only the points it matched: here the near
// half of a grid of points that every view's frustum holds. Its far bound must still reach the
// grid's far end (the points in its frustum), not the depth of its own matches; its near bound
// stays its own; a point that only a source sees, outside the photo's frustum, counts for neither.
// Cameras share one orientation, so a point's depth is the same in every view.
TEST(NormalizeTest, ARegisteredPhotosFarBoundCoversThePointsInItsFrustum) {
  testing::TempDir dir;
  const Workspace ws(dir / "ws");
  ColmapModel model;
  model.cameras[1] = {1, 0, 100, 100, {50, 50, 50}};  // SIMPLE_PINHOLE f = 50: |x - c| < z fills the image
  const std::vector<double> centres = {-0.2, 0.0, 0.2, 0.1};
  const std::vector<std::string> names = {"a.png", "b.png", "c.png", "hold.png"};
  for (uint32_t i = 0; i < 4; ++i) model.images[i + 1] = {i + 1, {1, 0, 0, 0}, {-centres[i], 0, 0}, 1, names[i], {}, {}};
  auto add_point = [&](const Eigen::Vector3d& xyz, const std::vector<uint32_t>& seen_by) {
    ColmapPoint3D point;
    point.point3d_id = model.points3d.size() + 1;
    point.xyz = xyz;
    for (uint32_t image_id : seen_by) {
      ColmapImage& image = model.images[image_id];
      point.track.push_back({image_id, static_cast<uint32_t>(image.point3d_ids.size())});
      image.points2d.emplace_back(50 * (xyz.x() - centres[image_id - 1]) / xyz.z() + 50, 50 * xyz.y() / xyz.z() + 50);
      image.point3d_ids.push_back(point.point3d_id);
    }
    model.points3d[point.point3d_id] = point;
  };
  for (int z = 2; z <= 10; ++z)
    for (double x : {-1.0, -0.5, 0.0, 0.5, 1.0})
      for (double y : {-1.0, 0.0, 1.0}) add_point({x, y, static_cast<double>(z)}, z <= 5 ? std::vector<uint32_t>{1, 2, 3, 4} : std::vector<uint32_t>{1, 2, 3});
  add_point({-50.0, 0, 50}, {1});  // in a.png's frustum (|x + 0.2| < z), outside hold.png's (|x - 0.1| > z)
  fs::create_directories(ws.SparseDir());
  WriteColmapModelText(model, ws.SparseDir());
  StageRecord registered;
  registered.status = "done";
  registered.params = {{"names", {"hold.png"}}};
  ws.WriteStage("register", registered);
  ASSERT_EQ(RunCli({"normalize", "--workspace", ws.root().string()}).status, 0);

  const Scene scene = ReadSceneJson(ws.CamerasPath());
  const SceneView* hold = scene.Find("hold.png");
  const SceneView* b = scene.Find("b.png");  // sees the whole grid and nothing else
  ASSERT_TRUE(hold && b);
  EXPECT_EQ(hold->split, "test");
  EXPECT_NEAR(b->far / b->near, 10.0 / 2.0, 1e-9);
  EXPECT_NEAR(hold->near, b->near, 1e-9);
  EXPECT_NEAR(hold->far, b->far, 1e-9);  // its own matches alone would give half of it
}

}  // namespace
}  // namespace sparsenvs
