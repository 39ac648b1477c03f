// sfm + normalize on the shipped example photos against the LLFF release's poses for the same
// photos, and the bad inputs that must be refused before anything is written.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>

#include "io/atomic_file.h"
#include "io/llff.h"
#include "io/scene.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using testing::RunCli;

double AngleDeg(const Eigen::Matrix3d& r) { return std::acos(std::clamp((r.trace() - 1) / 2, -1.0, 1.0)) * 180 / M_PI; }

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
  // Umeyama similarity from the estimated camera centres onto the reference ones.
  Eigen::Matrix3d src, dst;
  for (int i = 0; i < 3; ++i) {
    ASSERT_EQ(estimated.views[i].name, reference.views[i].name);
    src.col(i) = estimated.views[i].cam_from_world.centre;
    dst.col(i) = reference.views[i].cam_from_world.centre;
  }
  const Eigen::Matrix4d sim = Eigen::umeyama(src, dst, true);
  const Eigen::Matrix3d a = sim.topLeftCorner<3, 3>() / std::cbrt(sim.topLeftCorner<3, 3>().determinant());
  double extent = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) extent = std::max(extent, (dst.col(i) - dst.col(j)).norm());
  for (int i = 0; i < 3; ++i) {
    const SceneView& e = estimated.views[i];
    const SceneView& ref = reference.views[i];
    // Aligned rotation: cam_from_world_ref ~ R_est * A^T.
    const double rotation_error = AngleDeg(ref.cam_from_world.rotation * (e.cam_from_world.rotation * a.transpose()).transpose());
    const Eigen::Vector3d aligned = (sim * e.cam_from_world.centre.homogeneous()).head<3>();
    const double centre_error = (aligned - ref.cam_from_world.centre).norm() / extent;
    const double focal_error = std::abs(e.camera.fx / ref.camera.fx - 1);
    std::printf("%s: rotation error %.3f deg, centre error %.2f %% of extent, focal error %.3f %%\n", e.name.c_str(), rotation_error,
                100 * centre_error, 100 * focal_error);
    EXPECT_LT(rotation_error, 2.0) << e.name;
    EXPECT_LT(centre_error, 0.05) << e.name;
    EXPECT_LT(focal_error, 0.02) << e.name;
  }
  // LLFF bounds in the normalized frame: the smallest near is 1 / 0.75.
  double min_near = INFINITY;
  for (const SceneView& v : estimated.views) min_near = std::min(min_near, v.near);
  EXPECT_NEAR(min_near, 1 / 0.75, 1e-9);
  EXPECT_EQ(ReadFile(dir / "ws/scene/poses_bounds.npy").size(), 80u + 3 * 17 * 8);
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
}

}  // namespace
}  // namespace sparsenvs
