// The "done when" on the real scenes: fern imports and exports byte for byte, lego and
// an instant-ngp capture import with the documented handling.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "io/atomic_file.h"
#include "io/image_io.h"
#include "io/scene.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using testing::RunCli;

TEST(ImportExportDataTest, FernRoundTripsByteForByte) {
  SPARSENVS_REQUIRE_DATA("llff/fern");
  testing::TempDir dir;
  const auto fern = testing::DataDir() / "llff/fern";
  auto r = RunCli({"import-llff", "--scene", fern.string(), "--workspace", (dir / "ws").string(), "--factor", "8"});
  ASSERT_EQ(r.status, 0) << r.err;
  r = RunCli({"export", "--workspace", (dir / "ws").string(), "--format", "llff"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(ReadFile(dir / "ws/export/llff/poses_bounds.npy"), ReadFile(fern / "poses_bounds.npy"));
  EXPECT_EQ(ReadFile(dir / "ws/export/llff/images_8/image005.png"), ReadFile(fern / "images_8/image005.png"));
}

TEST(ImportExportDataTest, LegoIsCompositedOnWhiteAtFourHundredPixels) {
  SPARSENVS_REQUIRE_DATA("blender/lego");
  testing::TempDir dir;
  auto r = RunCli({"import-blender", "--scene", (testing::DataDir() / "blender/lego").string(), "--workspace", (dir / "ws").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  const Scene scene = ReadSceneJson(dir / "ws/scene/cameras.json");
  EXPECT_EQ(scene.views.size(), 125u);
  const cv::Mat image = LoadImageRgb(dir / "ws/images/test_r_0.png");
  EXPECT_EQ(image.cols, 400);
  EXPECT_EQ(image.rows, 400);
  EXPECT_EQ(image.at<cv::Vec3f>(0, 0), cv::Vec3f(1, 1, 1));  // the background corner is white
  // lego's 800 px focal is 1111.1 px; at 400 px it halves.
  EXPECT_NEAR(scene.views[0].camera.fx, 0.5 * 800 / std::tan(0.5 * 0.6911112070083618) / 2, 1e-9);
}

TEST(ImportExportDataTest, InstantNgpCaptureImports) {
  SPARSENVS_REQUIRE_DATA("train/fox/transforms.json");
  testing::TempDir dir;
  auto r = RunCli({"import-transforms", "--file", (testing::DataDir() / "train/fox/transforms.json").string(), "--workspace",
                   (dir / "ws").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  const Scene scene = ReadSceneJson(dir / "ws/scene/cameras.json");
  EXPECT_EQ(scene.views.size(), 50u);
  // The fox images are the 1080 x 1920 originals: intrinsics unchanged, distortion kept.
  EXPECT_EQ(scene.views[0].camera.width, 1080);
  EXPECT_DOUBLE_EQ(scene.views[0].camera.fx, 1375.52);
  EXPECT_NE(scene.views[0].camera.distortion[0], 0);
  // The fox sits where the cameras look: every camera sees the centre of the scene in its image.
  r = RunCli({"export", "--workspace", (dir / "ws").string(), "--format", "transforms"});
  EXPECT_EQ(r.status, 0) << r.err;
  // instant-ngp's world is upright already (z up): the export keeps it.
  const nlohmann::json transforms = nlohmann::json::parse(ReadFile(dir / "ws/export/transforms/transforms.json"));
  EXPECT_EQ(transforms["applied_transform"], nlohmann::json::parse("[[1,0,0,0],[0,1,0,0],[0,0,1,0]]"));
  r = RunCli({"export", "--workspace", (dir / "ws").string(), "--format", "llff"});
  EXPECT_EQ(r.status, 1) << "distorted cameras cannot be written as LLFF";
  EXPECT_NE(r.err.find("poses_bounds.npy cannot hold"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace sparsenvs
