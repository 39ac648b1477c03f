// sfm + normalize on the shipped example photos against the LLFF release's poses for the same
// photos, and the bad inputs that must be refused before anything is written.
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
#include "pipeline/pose_error.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using testing::RunCli;

// Reference cameras moved by a known similarity: ComparePoses must see through it, and see a
// rotation error of exactly the amount added to one camera.
TEST(PoseErrorTest, UndoesASimilarityAndMeasuresWhatIsLeft) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 5, 64, 48, 1);
  const Scene reference = LoadLlffScene(dir / "scene", 1);
  Scene moved = reference;
  const Eigen::Matrix3d a = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const double s = 3.5;
  const Eigen::Vector3d t(4, -2, 9);
  for (SceneView& v : moved.views) {
    v.cam_from_world.centre = s * a * v.cam_from_world.centre + t;
    v.cam_from_world.rotation = v.cam_from_world.rotation * a.transpose();
  }
  moved.views[2].cam_from_world.rotation = Eigen::AngleAxisd(M_PI / 180, Eigen::Vector3d::UnitY()).toRotationMatrix() * moved.views[2].cam_from_world.rotation;
  moved.views[3].camera.fx *= 1.01;
  for (const PoseError& e : ComparePoses(moved, reference)) {
    EXPECT_NEAR(e.rotation_deg, e.name == "img_002.png" ? 1.0 : 0.0, 1e-6) << e.name;
    EXPECT_NEAR(e.centre_percent, 0, 1e-6) << e.name;
    EXPECT_NEAR(e.focal_percent, e.name == "img_003.png" ? 1.0 : 0.0, 1e-9) << e.name;
  }
}

TEST(SfmTest, ThreeExamplePhotosGiveTheReferencePoses) {
  if (!testing::HaveProgram("colmap")) {
    if (std::getenv("SPARSENVS_REQUIRE_DATA")) FAIL() << "colmap is not installed (bash scripts/setup.sh)";
    GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  }
  testing::TempDir dir;
  const fs::path example = fs::path(SPARSENVS_SOURCE_DIR) / "examples/fern3";
  auto r = RunCli({"sfm", "--images", (example / "images").string(), "--workspace", (dir / "ws").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("registered 3/3"), std::string::npos) << r.out;
  r = RunCli({"normalize", "--workspace", (dir / "ws").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  for (const char* log : {"feature_extractor", "exhaustive_matcher", "mapper"})
    EXPECT_TRUE(fs::exists(dir / "ws/colmap/logs" / (std::string(log) + ".log"))) << log;

  const Scene estimated = ReadSceneJson(dir / "ws/scene/cameras.json");
  const Scene reference = LoadLlffScene(example, 1);
  ASSERT_EQ(estimated.views.size(), 3u);
  ASSERT_EQ(estimated.views[0].name, reference.views[0].name);
  for (const PoseError& e : ComparePoses(estimated, reference)) {
    std::printf("%s: rotation error %.3f deg, centre error %.2f %% of extent, focal error %.3f %%\n", e.name.c_str(), e.rotation_deg,
                e.centre_percent, e.focal_percent);
    EXPECT_LT(e.rotation_deg, 2.0) << e.name;
    EXPECT_LT(e.centre_percent, 5.0) << e.name;
    EXPECT_LT(e.focal_percent, 2.0) << e.name;
  }
  // LLFF bounds in the normalized frame: the smallest near is 1 / 0.75.
  double min_near = INFINITY;
  for (const SceneView& v : estimated.views) min_near = std::min(min_near, v.near);
  EXPECT_NEAR(min_near, 1 / 0.75, 1e-9);
  EXPECT_EQ(ReadFile(dir / "ws/scene/poses_bounds.npy").size(), 80u + 3 * 17 * 8);

  // The held-out photo registers into the fixed model: the sources do not move, and its pose
  // matches the reference as well as theirs do.
  const ColmapModel before = ReadColmapModel(dir / "ws/colmap/sparse/0");
  r = RunCli({"register", "--workspace", (dir / "ws").string(), "--images", (example / "holdout/images").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  const ColmapModel after = ReadColmapModel(dir / "ws/colmap/sparse/0");
  ASSERT_EQ(after.images.size(), 4u);
  for (const auto& [id, image] : before.images) {
    EXPECT_EQ(after.images.at(id).qvec, image.qvec) << image.name;
    EXPECT_EQ(after.images.at(id).tvec, image.tvec) << image.name;
  }
  ASSERT_EQ(RunCli({"normalize", "--workspace", (dir / "ws").string()}).status, 0);
  const Scene with_holdout = ReadSceneJson(dir / "ws/scene/cameras.json");
  ASSERT_EQ(with_holdout.Split("test").size(), 1u);
  EXPECT_EQ(with_holdout.Split("test")[0]->name, "IMG_4032.JPG");
  Scene all_reference = reference;
  all_reference.views.push_back(LoadLlffScene(example / "holdout", 1).views[0]);
  for (const PoseError& e : ComparePoses(with_holdout, all_reference)) {
    std::printf("with holdout %s: rotation error %.3f deg, centre error %.2f %%\n", e.name.c_str(), e.rotation_deg, e.centre_percent);
    EXPECT_LT(e.rotation_deg, 2.0) << e.name;
    EXPECT_LT(e.centre_percent, 5.0) << e.name;
  }
}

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

void ExpectPosesOf(const fs::path& ws, const Scene& truth, double max_rotation_deg, double max_centre_percent) {
  ASSERT_EQ(RunCli({"normalize", "--workspace", ws.string()}).status, 0);
  const Scene estimated = ReadSceneJson(ws / "scene/cameras.json");
  ASSERT_EQ(estimated.views.size(), truth.views.size());
  for (const PoseError& e : ComparePoses(estimated, truth)) {
    std::printf("  %s: rotation %.3f deg (relative %.3f), centre %.3f %% of extent, focal %.3f %%\n", e.name.c_str(), e.rotation_deg,
                e.relative_rotation_deg, e.centre_percent, e.focal_percent);
    EXPECT_LT(e.rotation_deg, max_rotation_deg) << e.name;
    EXPECT_LT(e.relative_rotation_deg, max_rotation_deg) << e.name;
    if (truth.views.size() > 2) {  // a pair has no centre error to speak of: its baseline's direction is all there is
      EXPECT_LT(e.centre_percent, max_centre_percent) << e.name;
    }
  }
}

bool HaveColmap() {
  if (testing::HaveProgram("colmap")) return true;
  if (std::getenv("SPARSENVS_REQUIRE_DATA")) ADD_FAILURE() << "colmap is not installed (bash scripts/setup.sh)";
  return false;
}

// COLMAP's mapper and our few-view solver, each on its own, recover the known cameras of three
// rendered photos; the solver also places a pair, where only rotations and the baseline's direction exist.
TEST(SfmTest, ProceduralSceneGivesItsKnownCamerasWithEitherMapper) {
  if (!HaveColmap()) GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  testing::TempDir dir;
  const Scene truth = testing::WriteRoomCornerPhotos(dir / "three", 3);
  for (const std::string mapper : {"colmap", "own"}) {
    SCOPED_TRACE(mapper);
    const fs::path ws = dir / ("ws_" + mapper);
    const auto r = RunCli({"sfm", "--images", (dir / "three").string(), "--workspace", ws.string(), "--focal-px", "560", "--mapper", mapper});
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_NE(r.out.find("registered 3/3"), std::string::npos) << r.out;
    std::printf("%s", r.out.c_str());
    ExpectPosesOf(ws, truth, 0.2, 0.5);
  }

  // COLMAP's mapper made to give up (no initial pair can have that many inliers): with --mapper
  // colmap that is an error that names the log and keeps the earlier model; auto falls back.
  const fs::path ws = dir / "ws_colmap";
  const auto images_before = testing::Snapshot(ws / "images");
  const auto model_before = testing::Snapshot(ws / "colmap/sparse");
  auto r = RunCli({"sfm", "--images", (dir / "three").string(), "--workspace", ws.string(), "--focal-px", "560", "--mapper", "colmap",
                   "--init-min-num-inliers", "100000"});
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("colmap.failed/logs/mapper.log"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_TRUE(fs::exists(ws / "colmap.failed/logs/mapper.log"));
  EXPECT_EQ(testing::Snapshot(ws / "images"), images_before);
  EXPECT_EQ(testing::Snapshot(ws / "colmap/sparse"), model_before);
  r = RunCli({"sfm", "--images", (dir / "three").string(), "--workspace", ws.string(), "--focal-px", "560", "--init-min-num-inliers", "100000"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("few-view solver registered 3/3"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("colmap mapper"), std::string::npos) << "the fallback is announced: " << r.err;
  EXPECT_FALSE(fs::exists(ws / "colmap.failed")) << "a successful run clears the failed one";
  const std::string manifest = ReadFile(ws / "manifest.json");
  EXPECT_NE(manifest.find("by the few-view solver (colmap mapper"), std::string::npos);
  ExpectPosesOf(ws, truth, 0.2, 0.5);

  const Scene pair = testing::WriteRoomCornerPhotos(dir / "two", 2);
  r = RunCli({"sfm", "--images", (dir / "two").string(), "--workspace", (dir / "ws_pair").string(), "--focal-px", "560", "--mapper", "own"});
  ASSERT_EQ(r.status, 0) << r.err;
  std::printf("%s", r.out.c_str());
  ExpectPosesOf(dir / "ws_pair", pair, 0.2, 0.5);
}

TEST(SfmTest, RefusesBadPhotoFoldersBeforeWritingAnything) {
  testing::TempDir dir;
  cv::Mat image(48, 64, CV_8UC3);
  cv::randu(image, 0, 255);
  const fs::path ws = dir / "ws";
  auto expect_refused = [&](const fs::path& images, const std::string& mention) {
    const auto r = RunCli({"sfm", "--images", images.string(), "--workspace", ws.string()});
    EXPECT_EQ(r.status, 1) << r.err;
    EXPECT_NE(r.err.find(mention), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_FALSE(fs::exists(ws)) << "nothing may be written for " << mention;
  };
  fs::create_directories(dir / "empty");
  expect_refused(dir / "empty", "holds no images");
  expect_refused(dir / "missing", "not a folder of photos");
  fs::create_directories(dir / "one");
  cv::imwrite((dir / "one/a.png").string(), image);
  expect_refused(dir / "one", "needs at least 2");
  fs::create_directories(dir / "same");
  cv::imwrite((dir / "same/a.png").string(), image);
  fs::copy_file(dir / "same/a.png", dir / "same/b.png");
  expect_refused(dir / "same", "identical");
  fs::create_directories(dir / "mixed");
  cv::imwrite((dir / "mixed/a.png").string(), image);
  cv::Mat other(40, 64, CV_8UC3, cv::Scalar(1, 2, 3));
  cv::imwrite((dir / "mixed/b.png").string(), other);
  expect_refused(dir / "mixed", "one camera");
  fs::create_directories(dir / "broken");
  cv::imwrite((dir / "broken/a.png").string(), image);
  testing::WriteBytes(dir / "broken/b.jpg", "not a photo");
  expect_refused(dir / "broken", "b.jpg");

  // A workspace holding an imported scene is not overwritten by sfm.
  testing::WriteSyntheticLlffScene(dir / "llff", 3, 64, 48, 1);
  ASSERT_EQ(RunCli({"import-llff", "--scene", (dir / "llff").string(), "--workspace", ws.string(), "--factor", "1"}).status, 0);
  const auto before = testing::Snapshot(ws);
  const auto r = RunCli({"sfm", "--images", (dir / "llff/images").string(), "--workspace", ws.string()});
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("holds an imported scene"), std::string::npos) << r.err;
  EXPECT_EQ(testing::Snapshot(ws), before);
}

}  // namespace
}  // namespace sparsenvs
