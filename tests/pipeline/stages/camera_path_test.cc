// The camera path: LLFF's spiral stays upright and looks at the scene; the orbit circles the point the
// cameras look at.
#include "pipeline/stages/camera_path.h"

#include <gtest/gtest.h>
#include <torch/script.h>
#include <Eigen/Geometry>
#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include "io/atomic_file.h"
#include "io/check.h"
#include "io/scene.h"
#include "io/workspace.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/render_image.h"
#include "pipeline/render/training_data.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"
#include "pipeline/sfm/import.h"
#include "tests/pipeline/stages/workspace_fixture.h"
#include "tests/pipeline/tiny_weights.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

// A scene of cameras that all look down world +z with image "up" along world -y (OpenCV axes:
// rotation = identity), spread over a small x-y grid, with the content at depth 5..10.
TrainingScene GridScene(SceneKind kind) {
  TrainingScene scene;
  scene.kind = kind;
  for (int i = 0; i < 6; ++i) {
    TrainingView v;
    v.name = "v" + std::to_string(i);
    v.cam_from_world.centre = Eigen::Vector3d(0.3 * (i % 3), 0.2 * (i / 3), 0);
    v.near = 5, v.far = 10;
    scene.views.push_back(v);
  }
  return scene;
}

TEST(CameraPathTest, TheSpiralStaysUprightAndLooksAtTheScene) {
  const TrainingScene scene = GridScene(SceneKind::kForwardFacing);
  const std::vector<Rigid3> path = CameraPath(scene, {0, 1, 2, 3, 4, 5}, 12);
  ASSERT_EQ(path.size(), 12u);
  for (const Rigid3& c : path) {
    EXPECT_LT(c.OrthonormalityError(), 1e-12);
    EXPECT_NEAR(c.rotation.determinant(), 1, 1e-12);
    EXPECT_GT(c.ViewDirection().z(), 0.99);      // forward, like the sources
    EXPECT_GT(c.rotation.row(1).y(), 0.99);      // image down is world +y, like the sources: not upside down
    EXPECT_GT(c.rotation.row(0).x(), 0.99);      // image right is world +x: not mirrored
    EXPECT_LT(std::abs(c.centre.z()), 1.0);      // stays near the capture plane
    // Moves within the spread of the sources (radius: 90th percentile of their offsets).
    EXPECT_LT(std::abs(c.centre.x() - 0.3), 0.31);
    EXPECT_LT(std::abs(c.centre.y() - 0.1), 0.11);
  }
  EXPECT_GT((path[0].centre - path[3].centre).norm(), 0.05) << "the path should move";
}

TEST(CameraPathTest, TheOrbitCirclesThePointTheCamerasLookAt) {
  TrainingScene scene;
  scene.kind = SceneKind::kObject;
  for (int i = 0; i < 8; ++i) {
    const double a = 2 * M_PI * i / 8;
    TrainingView v;
    v.name = "v" + std::to_string(i);
    const Eigen::Vector3d centre(4 * std::cos(a), -1.0, 4 * std::sin(a));  // 1 above the origin (world -y is up)
    const Eigen::Vector3d forward = (-centre).normalized(), down(0, 1, 0);
    const Eigen::Vector3d right = down.cross(forward).normalized();
    v.cam_from_world.rotation.row(0) = right.transpose();
    v.cam_from_world.rotation.row(1) = forward.cross(right).transpose();
    v.cam_from_world.rotation.row(2) = forward.transpose();
    v.cam_from_world.centre = centre;
    v.near = 2, v.far = 6;
    scene.views.push_back(v);
  }
  const std::vector<Rigid3> path = CameraPath(scene, {0, 1, 2, 3, 4, 5, 6, 7}, 10);
  for (const Rigid3& c : path) {
    EXPECT_NEAR((c.centre - Eigen::Vector3d(0, c.centre.y(), 0)).norm(), 4, 1e-6);  // radius 4 about the y axis
    EXPECT_NEAR(c.centre.y(), -1, 1e-6);                                             // at the cameras' height
    EXPECT_GT(c.ViewDirection().dot(-c.centre.normalized()), 1 - 1e-9);             // looking at the origin
    EXPECT_GT(c.rotation.row(1).y(), 0.9);                                           // upright
  }
  // A radius of one's own; the orbit of a forward-facing scene when asked for.
  for (const Rigid3& c : CameraPath(scene, {0, 1, 2, 3, 4, 5, 6, 7}, 10, "orbit", 2.5))
    EXPECT_NEAR((c.centre - Eigen::Vector3d(0, c.centre.y(), 0)).norm(), 2.5, 1e-6);
  scene.kind = SceneKind::kForwardFacing;
  for (const Rigid3& c : CameraPath(scene, {0, 1, 2, 3, 4, 5, 6, 7}, 10, "orbit"))
    EXPECT_NEAR((c.centre - Eigen::Vector3d(0, c.centre.y(), 0)).norm(), 4, 1e-6);
  testing::ExpectError([&] { CameraPath(scene, {0, 1}, 4, "zigzag"); }, "--path must be");
}

// Through the sources: the first and last frames are the end sources, a frame at a source's place
// in the spline is that source exactly, and between them the path is a rigid camera moving smoothly,
// its rotation between its neighbours'.
TEST(CameraPathTest, ThroughSourcesPassesEverySourceInOrderAlongTheirSpread) {
  TrainingScene scene;
  scene.kind = SceneKind::kForwardFacing;
  const std::vector<double> xs = {0.6, 0.0, 0.3};  // given out of order: the path sorts them along x
  for (size_t i = 0; i < xs.size(); ++i) {
    TrainingView v;
    v.name = "v" + std::to_string(i);
    v.cam_from_world.rotation = Eigen::AngleAxisd(0.2 * xs[i], Eigen::Vector3d::UnitY()).toRotationMatrix();
    v.cam_from_world.centre = Eigen::Vector3d(xs[i], 0.05 * i, 0);
    v.near = 1, v.far = 5;
    scene.views.push_back(v);
  }
  const std::vector<Rigid3> path = CameraPath(scene, {0, 1, 2}, 9, "through-sources");
  ASSERT_EQ(path.size(), 9u);
  const bool forward = path.front().centre.x() < path.back().centre.x();
  const std::vector<int> order = forward ? std::vector<int>{1, 2, 0} : std::vector<int>{0, 2, 1};
  for (int k = 0; k < 3; ++k) {  // frames 0, 4 and 8 sit at the three sources
    const Rigid3& at = path[4 * k];
    const Rigid3& source = scene.views[order[k]].cam_from_world;
    EXPECT_LT((at.centre - source.centre).norm(), 1e-12) << k;
    EXPECT_LT((at.rotation - source.rotation).cwiseAbs().maxCoeff(), 1e-12) << k;
  }
  for (size_t f = 0; f < path.size(); ++f) {
    EXPECT_LT(path[f].OrthonormalityError(), 1e-12);
    if (f > 0) {
      EXPECT_LT((path[f].centre - path[f - 1].centre).norm(), 0.2) << "no jumps";
    }
  }
  // Halfway between two sources the rotation is halfway between theirs (slerp about one axis).
  const double angle = Eigen::AngleAxisd(path[2].rotation).angle();
  EXPECT_NEAR(angle, 0.5 * 0.2 * (scene.views[order[0]].cam_from_world.centre.x() + scene.views[order[1]].cam_from_world.centre.x()), 1e-9);
}

}  // namespace
}  // namespace sparsenvs
