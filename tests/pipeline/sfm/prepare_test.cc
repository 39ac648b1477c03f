// `prepare` on rendered photos of a known scene: the LLFF scene it writes holds the known cameras
// (after the similarity COLMAP cannot know); and the captures it must refuse, each with one line and
// nothing left beside the scene folder.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <sstream>
#include <opencv2/imgcodecs.hpp>

#include "io/atomic_file.h"
#include "io/llff.h"
#include "io/scene.h"
#include "pipeline/sfm/pose_error.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using testing::RunCli;

// Lines of stderr other than notices (a guessed focal is announced on a line of its own).
int ErrorLines(const std::string& err) {
  int lines = 0;
  std::istringstream in(err);
  for (std::string line; std::getline(in, line);) lines += line.find("notice:") == std::string::npos;
  return lines;
}

// The names a folder holds, sorted.
std::vector<std::string> Entries(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

TEST(PrepareTest, RenderedCaptureBecomesAnLlffSceneWithItsKnownCameras) {
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  testing::TempDir dir;
  const Scene truth = testing::WriteRoomCornerPhotos(dir / "photos", 10);
  const fs::path out = dir / "runs/corner";
  const auto r = RunCli({"prepare", "--images", (dir / "photos").string(), "--out", out.string(), "--focal-px", "560", "--max-image-size", "320", "--report",
                         (dir / "runs/corner.json").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  std::printf("%s", r.out.c_str());
  EXPECT_NE(r.out.find("registered 10/10"), std::string::npos) << r.out;
  EXPECT_EQ(Entries(dir / "runs"), (std::vector<std::string>{"corner", "corner.json"})) << "nothing staged is left";
  EXPECT_EQ(ReadFile(out / "prepare.json"), ReadFile(dir / "runs/corner.json"));
  const json report = json::parse(ReadFile(out / "prepare.json"));
  EXPECT_EQ(report["status"], "prepared");
  EXPECT_EQ(report["registered"], 10);
  EXPECT_LT(report["mean_reprojection_error_px"].get<double>(), 1.5);

  // The scene reads as LLFF (rows pair with images by name) and holds the rendered cameras, at the
  // half size COLMAP was given: the rendering camera is distortion-free, so the undistorted focal is
  // the true one, scaled.
  const Scene scene = LoadLlffScene(out, 1);
  ASSERT_EQ(scene.views.size(), 10u);
  for (const PoseError& e : ComparePoses(scene, truth)) {
    std::printf("  %s: rotation %.3f deg, centre %.3f %% of extent, focal %.3f %%\n", e.name.c_str(), e.rotation_deg, e.centre_percent,
                e.focal_percent);
    EXPECT_LT(e.rotation_deg, 0.2) << e.name;
    EXPECT_LT(e.centre_percent, 0.5) << e.name;
    EXPECT_LT(e.focal_percent, 1.0) << e.name;
  }
  // Bounds from the points: the walls are 6-8 units from the cameras (RoomCorner), so each view's
  // far / near ratio is that of the room's depth range, whatever scale COLMAP chose.
  for (const SceneView& v : scene.views) {
    EXPECT_GT(v.near, 0) << v.name;
    EXPECT_GT(v.far / v.near, 1.1) << v.name;
    EXPECT_LT(v.far / v.near, 4.0) << v.name;
  }
  EXPECT_TRUE(fs::exists(out / "sparse/0/cameras.bin"));
  EXPECT_TRUE(fs::exists(out / "colmap/logs/mapper.log"));

  // An existing scene folder is not overwritten without --force.
  const auto before = testing::Snapshot(out);
  const auto again = RunCli({"prepare", "--images", (dir / "photos").string(), "--out", out.string()});
  EXPECT_EQ(again.status, 1);
  EXPECT_NE(again.err.find("exists"), std::string::npos) << again.err;
  EXPECT_EQ(testing::Snapshot(out), before);
}

// The room's photos at a sixth of their contrast. SIFT's peak threshold applies to the difference of
// Gaussians, which scales with the contrast: COLMAP's default threshold (0.0067) then keeps the
// features a threshold of 0.04 would keep at full contrast, too few to start a model, while the
// second attempt's (0.001) keeps about those of the default. The scene it makes holds the known
// cameras as the full-contrast one does.
TEST(PrepareTest, FaintPhotosArePlacedByTheSecondAttempt) {
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  testing::TempDir dir;
  const Scene truth = testing::WriteRoomCornerPhotos(dir / "faint", 10);
  for (const SceneView& v : truth.views) {
    const std::string path = (dir / "faint" / v.name).string();
    cv::Mat image = cv::imread(path);
    image.convertTo(image, -1, 1.0 / 6, 128 * (1 - 1.0 / 6));
    cv::imwrite(path, image);
  }
  const std::vector<std::string> args = {"prepare", "--images", (dir / "faint").string(), "--focal-px", "560", "--max-image-size", "320"};
  std::vector<std::string> once = args;
  once.insert(once.end(), {"--out", (dir / "once").string(), "--settings", "default"});
  const auto r1 = RunCli(once);
  EXPECT_EQ(r1.status, 1) << r1.out;
  EXPECT_NE(r1.err.find("refused"), std::string::npos) << r1.err;
  EXPECT_FALSE(fs::exists(dir / "once"));

  std::vector<std::string> twice = args;
  twice.insert(twice.end(), {"--out", (dir / "twice").string()});
  const auto r2 = RunCli(twice);
  ASSERT_EQ(r2.status, 0) << r2.err;
  std::printf("%s", r2.out.c_str());
  const json report = json::parse(ReadFile(dir / "twice/prepare.json"));
  EXPECT_EQ(report["registered"], 10);
  EXPECT_NE(report["settings"].get<std::string>().find("denser features"), std::string::npos) << report.dump();
  ASSERT_EQ(report["attempts"].size(), 2u);
  EXPECT_EQ(report["attempts"][0].get<std::string>().rfind("COLMAP's defaults: refused", 0), 0u) << report.dump();
  EXPECT_TRUE(fs::exists(dir / "twice/colmap/logs/mapper.log"));
  EXPECT_TRUE(fs::exists(dir / "twice/colmap/logs/mapper_dense.log"));
  for (const PoseError& e : ComparePoses(LoadLlffScene(dir / "twice", 1), truth)) {
    EXPECT_LT(e.rotation_deg, 0.3) << e.name;
    EXPECT_LT(e.centre_percent, 1.0) << e.name;
  }

  const auto bad = RunCli({"prepare", "--images", (dir / "faint").string(), "--out", (dir / "bad").string(), "--settings", "denser"});
  EXPECT_EQ(bad.status, 2) << "a usage error";
  EXPECT_NE(bad.err.find("--settings must be auto, default or dense, got 'denser'"), std::string::npos) << bad.err;
}

// Photos of one camera whose sizes differ by a few pixels (trimmed, or resized with rounding) are
// one camera: all are used centre-cropped to the smallest, which keeps the principal point at the
// centre, and the scene holds the known cameras.
TEST(PrepareTest, PhotosAFewPixelsApartAreCroppedToOneSize) {
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  testing::TempDir dir;
  const Scene truth = testing::WriteRoomCornerPhotos(dir / "photos", 10);
  const std::string trimmed = (dir / "photos" / truth.views[4].name).string();
  cv::imwrite(trimmed, cv::imread(trimmed)(cv::Rect(2, 3, 636, 474)).clone());
  const auto r = RunCli(
      {"prepare", "--images", (dir / "photos").string(), "--out", (dir / "scene").string(), "--focal-px", "560", "--max-image-size", "320"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("centre-cropped to 636x474"), std::string::npos) << r.err;
  const json report = json::parse(ReadFile(dir / "scene/prepare.json"));
  EXPECT_EQ(report["registered"], 10);
  for (const PoseError& e : ComparePoses(LoadLlffScene(dir / "scene", 1), truth)) {
    EXPECT_LT(e.rotation_deg, 0.2) << e.name;
    EXPECT_LT(e.centre_percent, 0.5) << e.name;
  }
  for (const auto& entry : fs::directory_iterator(dir / "photos")) EXPECT_TRUE(entry.is_regular_file()) << "the photos are left as they were";
  EXPECT_EQ(cv::imread(trimmed).cols, 636);
}

// Portrait photos among landscape ones (one camera, held upright for some): each is used turned a
// quarter turn clockwise, the same camera rolled by 90 degrees. Photos turned counter-clockwise from
// the known cameras' are turned back exactly, so the scene holds the known cameras, every image
// landscape.
TEST(PrepareTest, PhotosInTheOtherOrientationAreTurnedToTheUsualOne) {
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  testing::TempDir dir;
  const Scene truth = testing::WriteRoomCornerPhotos(dir / "photos", 10);
  std::vector<std::string> upright;
  for (int i : {2, 5, 8}) {
    const std::string path = (dir / "photos" / truth.views[i].name).string();
    cv::Mat turned;
    cv::rotate(cv::imread(path), turned, cv::ROTATE_90_COUNTERCLOCKWISE);
    cv::imwrite(path, turned);
    upright.push_back(truth.views[i].name);
  }
  const auto r = RunCli(
      {"prepare", "--images", (dir / "photos").string(), "--out", (dir / "scene").string(), "--focal-px", "560", "--max-image-size", "320"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("3 of 10 photos are portrait among landscape ones"), std::string::npos) << r.err;
  const json report = json::parse(ReadFile(dir / "scene/prepare.json"));
  EXPECT_EQ(report["registered"], 10);
  std::sort(upright.begin(), upright.end());
  EXPECT_EQ(report["turned"].get<std::vector<std::string>>(), upright);
  const Scene scene = LoadLlffScene(dir / "scene", 1);
  for (const SceneView& v : scene.views) EXPECT_GT(v.camera.width, v.camera.height) << v.name;
  for (const PoseError& e : ComparePoses(scene, truth)) {
    EXPECT_LT(e.rotation_deg, 0.2) << e.name;
    EXPECT_LT(e.centre_percent, 0.5) << e.name;
  }
  EXPECT_EQ(cv::imread((dir / "photos" / upright[0]).string()).rows, 640) << "the photos are left as they were";

  // A photo whose turned size is not the others' either is still refused, naming it.
  testing::WriteRoomCornerPhotos(dir / "odd", 8);
  cv::imwrite((dir / "odd/corner_7.png").string(), cv::Mat(400, 200, CV_8UC3, cv::Scalar(10, 20, 30)));
  const auto odd = RunCli({"prepare", "--images", (dir / "odd").string(), "--out", (dir / "odd_scene").string()});
  EXPECT_EQ(odd.status, 1);
  EXPECT_NE(odd.err.find("corner_7.png: is 200x400"), std::string::npos) << odd.err;
  EXPECT_FALSE(fs::exists(dir / "odd_scene"));
}

TEST(PrepareTest, RefusesCapturesItCannotMakeAScene) {
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  testing::TempDir dir;
  const fs::path runs = dir / "runs";
  fs::create_directories(runs / "earlier");
  testing::WriteBytes(runs / "earlier/keep.txt", "an earlier scene");
  const auto runs_before = testing::Snapshot(runs);
  const auto expect_refused = [&](const fs::path& images, const std::string& mention, bool with_report) {
    SCOPED_TRACE(images.filename().string());
    const fs::path report = dir / (images.filename().string() + ".json");
    const auto r = RunCli({"prepare", "--images", images.string(), "--out", (runs / "scene").string(), "--report", report.string(),
                           "--max-image-size", "320"});
    EXPECT_EQ(r.status, 1) << r.err;
    EXPECT_NE(r.err.find(mention), std::string::npos) << r.err;
    EXPECT_EQ(ErrorLines(r.err), 1) << r.err;
    EXPECT_EQ(testing::Snapshot(runs), runs_before) << "nothing in runs/ touched";
    EXPECT_EQ(Entries(runs), std::vector<std::string>{"earlier"});
    EXPECT_EQ(fs::exists(report), with_report);
    if (with_report) {
      EXPECT_EQ(json::parse(ReadFile(report))["status"], "refused");
    }
  };

  // Bad input, refused before COLMAP runs.
  testing::WriteRoomCornerPhotos(dir / "three", 3);
  expect_refused(dir / "three", "holds 3 photos", false);
  testing::WriteRoomCornerPhotos(dir / "mixed", 8);
  cv::Mat small(240, 320, CV_8UC3, cv::Scalar(10, 20, 30));
  cv::imwrite((dir / "mixed/corner_7.png").string(), small);
  expect_refused(dir / "mixed", "corner_7.png: is 320x240", false);
  testing::WriteRoomCornerPhotos(dir / "corrupt", 8);
  testing::WriteBytes(dir / "corrupt/corner_8.jpg", std::string("\xff\xd8\xff\xe0", 4) + "not the rest of a JPEG");
  expect_refused(dir / "corrupt", "corner_8.jpg", false);

  // COLMAP registers nothing: photos of noise share no features.
  fs::create_directories(dir / "noise");
  cv::RNG rng(3);
  for (int i = 0; i < 8; ++i) {
    cv::Mat noise(240, 320, CV_8UC3);
    rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
    cv::imwrite((dir / "noise" / ("noise_" + std::to_string(i) + ".png")).string(), noise);
  }
  expect_refused(dir / "noise", "registered no photos", true);

  // Too few of the photos placed: eight of the room and four of noise (8 / 12 < 80 %), named.
  testing::WriteRoomCornerPhotos(dir / "partly", 8);
  for (int i = 0; i < 4; ++i) {
    cv::Mat noise(480, 640, CV_8UC3);
    rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
    cv::imwrite((dir / "partly" / ("noise_" + std::to_string(i) + ".png")).string(), noise);
  }
  expect_refused(dir / "partly", "registered 8/12 photos, below 80% (not placed: noise_0.png", true);
  const json report = json::parse(ReadFile(dir / "partly.json"));
  EXPECT_EQ(report["unregistered"], (json{"noise_0.png", "noise_1.png", "noise_2.png", "noise_3.png"}));
}

}  // namespace
}  // namespace sparsenvs
