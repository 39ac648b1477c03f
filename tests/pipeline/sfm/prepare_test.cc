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
