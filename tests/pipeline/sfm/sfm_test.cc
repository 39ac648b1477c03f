// sfm + normalize on the shipped example photos against the LLFF release's poses for the same
// photos, and the bad inputs that must be refused before anything is written.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "io/atomic_file.h"
#include "io/camera.h"
#include "io/colmap_model.h"
#include "io/depth_io.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/scene.h"
#include "io/transforms_json.h"
#include "io/workspace.h"
#include "pipeline/sfm/few_view_sfm.h"
#include "pipeline/sfm/pose_error.h"
#include "pipeline/sfm/sfm.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using testing::RunCli;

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

  // A photo of nothing in the scene (noise, the camera's size) cannot be registered: one line naming
  // it, and the workspace as it was (photos, database, model, manifest), COLMAP's logs aside.
  auto without_logs = [&] {
    auto snapshot = testing::Snapshot(dir / "ws");
    for (auto it = snapshot.begin(); it != snapshot.end();) it = it->first.rfind("colmap/logs/", 0) == 0 ? snapshot.erase(it) : std::next(it);
    return snapshot;
  };
  const auto unregistered = without_logs();
  cv::Mat noise(756, 1008, CV_8UC3);
  cv::randu(noise, 0, 255);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 3);
  fs::create_directories(dir / "stranger");
  cv::imwrite((dir / "stranger/noise.jpg").string(), noise);
  r = RunCli({"register", "--workspace", (dir / "ws").string(), "--images", (dir / "stranger").string()});
  EXPECT_EQ(r.status, 1) << r.out;
  EXPECT_NE(r.err.find("noise.jpg"), std::string::npos) << r.err;
  EXPECT_EQ(testing::LineCount(r.err), 1) << r.err;
  EXPECT_EQ(without_logs(), unregistered);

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

  // The COLMAP export carries the sfm points and keypoints into the workspace's frame: each point
  // projects where the sfm model projects it (normalize's similarity moves points and cameras
  // together), and the images are beside the model.
  r = RunCli({"export", "--workspace", (dir / "ws").string(), "--format", "colmap-bin"});
  ASSERT_EQ(r.status, 0) << r.err;
  const ColmapModel sfm = ReadColmapModel(dir / "ws/colmap/sparse/0");
  const ColmapModel exported = ReadColmapModel(dir / "ws/export/colmap-bin/sparse/0");
  ASSERT_EQ(exported.points3d.size(), sfm.points3d.size());
  std::map<std::string, const ColmapImage*> by_name;
  for (const auto& [id, image] : exported.images) by_name[image.name] = &image;
  size_t checked = 0;
  double worst = 0;
  for (const auto& [id, point] : sfm.points3d)
    for (const ColmapTrackElement& t : point.track) {
      const ColmapImage& a = sfm.images.at(t.image_id);
      const ColmapImage& b = *by_name.at(a.name);
      ASSERT_EQ(b.point3d_ids.at(t.point2d_idx), id);
      const Eigen::Vector2d pa = CameraFromColmap(sfm.cameras.at(a.camera_id)).Project(RigidFromColmap(a.qvec, a.tvec) * point.xyz);
      const Eigen::Vector2d pb =
          CameraFromColmap(exported.cameras.at(b.camera_id)).Project(RigidFromColmap(b.qvec, b.tvec) * exported.points3d.at(id).xyz);
      worst = std::max(worst, (pa - pb).norm());
      ++checked;
    }
  EXPECT_GT(checked, 100u);
  EXPECT_LT(worst, 1e-6) << "px";
  EXPECT_TRUE(fs::exists(dir / "ws/export/colmap-bin/images/IMG_4032.JPG"));
  // The transforms export: its own images, its splits by file name, the same points as a PLY.
  r = RunCli({"export", "--workspace", (dir / "ws").string(), "--format", "transforms"});
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json transforms = nlohmann::json::parse(ReadFile(dir / "ws/export/transforms/transforms.json"));
  EXPECT_EQ(transforms["test_filenames"], nlohmann::json::array({"images/IMG_4032.JPG"}));
  EXPECT_EQ(transforms["train_filenames"].size(), 3u);
  ASSERT_EQ(transforms["ply_file_path"], "sparse_pc.ply");
  // The photos were taken upright: in the file's world every camera's up (the OpenGL +y, column 1
  // of transform_matrix) is near +z, as viewers expect. applied_transform turns the workspace's
  // world into the file's, the points with the cameras, and reading the file back undoes it.
  for (const nlohmann::json& frame : transforms["frames"]) EXPECT_GT(frame["transform_matrix"][2][1].get<double>(), 0.9) << frame["file_path"];
  Eigen::Matrix3d applied;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) applied(i, j) = transforms["applied_transform"][i][j].get<double>();
  EXPECT_LT((applied.transpose() * applied - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  const PointCloud cloud = ReadPly(dir / "ws/export/transforms/sparse_pc.ply");
  ASSERT_EQ(cloud.points.size(), exported.points3d.size());
  EXPECT_LT((cloud.points.front().cast<double>() - applied * exported.points3d.begin()->second.xyz).norm(), 1e-5);
  EXPECT_EQ(LoadTransformsScene(dir / "ws/export/transforms/transforms.json").views.size(), 4u);
  const std::vector<CameraFrame> back = ReadCameraFile(dir / "ws/export/transforms/transforms.json");
  ASSERT_EQ(back.size(), with_holdout.views.size());
  for (size_t i = 0; i < back.size(); ++i) {
    EXPECT_LT((back[i].cam_from_world.rotation - with_holdout.views[i].cam_from_world.rotation).norm(), 1e-9);
    EXPECT_LT((back[i].cam_from_world.centre - with_holdout.views[i].cam_from_world.centre).norm(), 1e-9);
  }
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

// COLMAP's mapper and our few-view solver, each on its own, recover the known cameras of three
// rendered photos; the solver also places a pair, where only rotations and the baseline's direction exist.
// The example's photos with their EXIF removed (as messengers and editors do): the focal starts as
// a guess (1.2 x the longer side, 48 % off here) and bundle adjustment refines it from four starts;
// the poses and the focal end near the LLFF release's, and the summary gives the focal the model has.
TEST(SfmTest, PhotosWithoutExifGetTheirFocalRefined) {
  testing::TempDir dir;
  const fs::path example = fs::path(SPARSENVS_SOURCE_DIR) / "examples/fern3";
  fs::create_directories(dir / "photos");
  for (const auto& entry : fs::directory_iterator(example / "images"))
    SaveImageRgb(dir / "photos" / entry.path().filename(), LoadImageRgb(entry.path()));  // OpenCV writes no EXIF
  auto r = RunCli({"sfm", "--images", (dir / "photos").string(), "--workspace", (dir / "ws").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("no usable EXIF focal"), std::string::npos) << r.err;
  EXPECT_NE(r.out.find("refined by bundle adjustment, the lowest reprojection error of 4 mapper runs from 504-2016 px"), std::string::npos)
      << r.out;
  // Each run is in the record, one of them kept, and the database starts from the guess again.
  const std::string message = nlohmann::json::parse(ReadFile(dir / "ws/manifest.json"))["stages"]["sfm"]["message"];
  ASSERT_NE(message.find("; steps "), std::string::npos) << message;
  const nlohmann::json runs = nlohmann::json::parse(message.substr(message.find("; steps ") + 8))["mapper_runs"];
  ASSERT_EQ(runs.size(), 4u) << message;
  int kept = 0;
  for (const auto& run : runs) kept += run.value("chosen", false);
  EXPECT_EQ(kept, 1) << message;
  EXPECT_EQ(ReadMatchDatabase(dir / "ws/colmap/database.db").cameras.begin()->second.params[0], 1209.6);
  for (int k = 0; k < 4; ++k) EXPECT_TRUE(fs::exists(dir / ("ws/colmap/logs/mapper_" + std::to_string(k) + ".log"))) << k;
  ASSERT_EQ(RunCli({"normalize", "--workspace", (dir / "ws").string()}).status, 0);
  for (const PoseError& e : ComparePoses(ReadSceneJson(dir / "ws/scene/cameras.json"), LoadLlffScene(example, 1))) {
    std::printf("without EXIF %s: rotation error %.3f deg, centre error %.2f %%, focal error %.2f %%\n", e.name.c_str(), e.rotation_deg,
                e.centre_percent, e.focal_percent);
    // Three photos of a sideways capture fix the focal to about a tenth (7.5-10.1 % over three
    // runs, which vary with COLMAP's random matching); the guess itself is 48 % off.
    EXPECT_LT(e.focal_percent, 15.0) << e.name;
    EXPECT_LT(e.rotation_deg, 3.0) << e.name;
  }
}

// Which of several mapper runs sfm keeps: only runs that placed every photo count, a run with under
// half the points of the fullest is not trusted for its low error, and the lowest error wins.
TEST(SfmTest, TheMapperRunKeptIsTheLowestErrorOfTheFullRuns) {
  auto run = [](int registered, int points, double error) {
    ModelStatistics s;
    s.registered = registered, s.points = points, s.mean_reprojection_error_px = error;
    return s;
  };
  EXPECT_EQ(ChooseMapperRun({run(3, 500, 0.40), run(3, 520, 0.30), run(3, 510, 0.35)}, 3), 1);
  EXPECT_EQ(ChooseMapperRun({run(3, 500, 0.40), run(2, 900, 0.10)}, 3), 0) << "a run that left a photo out";
  EXPECT_EQ(ChooseMapperRun({run(3, 1000, 0.40), run(3, 499, 0.20), run(3, 500, 0.30)}, 3), 2) << "499 is under half of 1000";
  EXPECT_EQ(ChooseMapperRun({run(3, 600, 0.30), run(3, 600, 0.30)}, 3), 0) << "a tie keeps the earlier";
  EXPECT_EQ(ChooseMapperRun({run(2, 600, 0.30), run(0, 0, 0)}, 3), -1);
  EXPECT_EQ(ChooseMapperRun({run(3, 0, 0)}, 3), -1) << "a model without points";
  EXPECT_EQ(ChooseMapperRun({}, 3), -1);
}

TEST(SfmTest, ProceduralSceneGivesItsKnownCamerasWithEitherMapper) {
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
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
