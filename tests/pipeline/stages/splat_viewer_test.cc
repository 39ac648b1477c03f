// The splat viewer page (pipeline/stages/splat_viewer.h) in headless Chromium: it loads offline,
// draws the splats where the camera sees them, and a turned camera draws something else.
#include "pipeline/stages/splat_viewer.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <random>

#include "io/atomic_file.h"
#include "pipeline/common/colmap_runner.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

// A screenshot of the page opened at `hash`, as CV_8UC3 BGR (the window holds the 200x150 canvas
// below a 40-pixel line of text).
cv::Mat Screenshot(const testing::TempDir& dir, const std::string& page, const std::string& hash, const std::string& name) {
  const std::filesystem::path png = dir / (name + ".png");
  const ProcessResult r = RunProcess({"chromium", "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                                      "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run", "--disable-background-networking",
                                      "--disable-component-update", "--disable-sync", "--user-data-dir=" + (dir / ("profile_" + name)).string(),
                                      "--window-size=200,190", "--virtual-time-budget=10000", "--screenshot=" + png.string(),
                                      "file://" + (dir / page).string() + "#" + hash},
                                     dir / (name + ".log"));
  EXPECT_EQ(r.exit_status, 0) << ReadFile(dir / (name + ".log"));
  return cv::imread(png.string(), cv::IMREAD_COLOR);
}

TEST(SplatViewerTest, DrawsTheSplatsAndMovesWithTheCamera) {
  if (!testing::HaveInstalledProgram("chromium")) GTEST_SKIP() << "chromium is not installed (bash scripts/setup.sh installs it)";
  // 400 coloured Gaussians in a 1 x 1 x 0.5 box 3 units in front of a camera at the origin.
  Splats s;
  s.Resize(400);
  std::mt19937 rng(2);
  std::uniform_real_distribution<float> u(-0.5f, 0.5f);
  for (int i = 0; i < 400; ++i) {
    s.position[3 * i] = u(rng), s.position[3 * i + 1] = u(rng), s.position[3 * i + 2] = 3 + u(rng);
    for (int k = 0; k < 3; ++k) s.log_scale[3 * i + k] = -3;
    s.rotation[4 * i] = 1;
    s.opacity[i] = 3;
    for (int c = 0; c < 3; ++c) s.sh[12 * i + 4 * c] = (i % 3 == c ? 0.5f : -0.5f) / kShC0;  // red, green or blue
  }
  Camera camera;
  camera.width = 200, camera.height = 150, camera.fx = camera.fy = 150, camera.cx = 100, camera.cy = 75;
  testing::TempDir dir;
  WriteSplatViewer(dir / "viewer.html", s, camera, Rigid3(), Eigen::Vector3d(0, 0, 3), "test");
  const std::string html = ReadFile(dir / "viewer.html");
  EXPECT_EQ(html.find("http"), std::string::npos) << "the page must not load anything";
  const cv::Mat straight = Screenshot(dir, "viewer.html", "yaw=0", "straight"), turned = Screenshot(dir, "viewer.html", "yaw=0.6", "turned");
  ASSERT_FALSE(straight.empty());
  ASSERT_FALSE(turned.empty());
  // The canvas: below the text line, 200 x 150 at scale 1.
  const cv::Rect canvas(0, 40, 200, 150);
  ASSERT_LE(canvas.br().y, straight.rows) << straight.cols << "x" << straight.rows;
  int coloured = 0, changed = 0;
  for (int y = canvas.y; y < canvas.br().y; ++y)
    for (int x = canvas.x; x < canvas.br().x; ++x) {
      const cv::Vec3b a = straight.at<cv::Vec3b>(y, x), b = turned.at<cv::Vec3b>(y, x);
      coloured += std::max({a[0], a[1], a[2]}) > 60;
      changed += cv::norm(cv::Vec3i(a) - cv::Vec3i(b)) > 40;
    }
  // The box's image is about 50 to 60 pixels square in the middle of the view.
  EXPECT_GT(coloured, 2000);
  EXPECT_LT(coloured, 6000);
  EXPECT_GT(changed, 1000);
  // Outside the box's image (about 70..130 x 45..105) the background stays black.
  const cv::Vec3b corner = straight.at<cv::Vec3b>(canvas.y + 3, 3);
  EXPECT_LT(std::max({corner[0], corner[1], corner[2]}), 30);
}

// The colour's view dependence: one large Gaussian at the orbit's centre, grey but for degree-1
// terms in x (red) and z (green). Seen along +z from the source camera, then with the camera
// orbited 0.6 rad either way, the pixel at its centre is alpha 0.99 over black times
//   red   = 0.5 - C1 sh3 dir_x,  green = 0.5 + C1 sh2 dir_z,  blue = 0.5,
// dir the unit vector from the camera to the Gaussian: (0, 0, 1), then (+-sin 0.6, 0, cos 0.6).
TEST(SplatViewerTest, ColoursFollowTheDirectionAsTheRasteriserComputesThem) {
  if (!testing::HaveInstalledProgram("chromium")) GTEST_SKIP() << "chromium is not installed (bash scripts/setup.sh installs it)";
  Splats s;
  s.Resize(1);
  s.position = {0, 0, 3};
  for (int k = 0; k < 3; ++k) s.log_scale[k] = std::log(0.3f);
  s.rotation[0] = 1;
  s.opacity[0] = 6;
  s.sh[3] = -0.8f;  // red, the x term
  s.sh[4 + 2] = 0.8f;  // green, the z term
  Camera camera;
  camera.width = 200, camera.height = 150, camera.fx = camera.fy = 150, camera.cx = 100, camera.cy = 75;
  testing::TempDir dir;
  WriteSplatViewer(dir / "viewer.html", s, camera, Rigid3(), Eigen::Vector3d(0, 0, 3), "colour");
  const double alpha = 0.99 * 255;
  auto expect_centre = [&](const std::string& hash, double red, double green, const char* name) {
    const cv::Mat shot = Screenshot(dir, "viewer.html", hash, name);
    ASSERT_FALSE(shot.empty());
    const cv::Vec3b bgr = shot.at<cv::Vec3b>(40 + 75, 100);
    EXPECT_NEAR(bgr[2], alpha * red, 4) << name;
    EXPECT_NEAR(bgr[1], alpha * green, 4) << name;
    EXPECT_NEAR(bgr[0], alpha * 0.5, 4) << name;
  };
  const double x = kShC1 * 0.8 * std::sin(0.6), z = kShC1 * 0.8;
  expect_centre("yaw=0", 0.5, 0.5 + z, "ahead");
  // Which way the camera moves for a positive yaw is the page's choice; the two turns are mirrored.
  const cv::Mat left = Screenshot(dir, "viewer.html", "yaw=0.6", "left"), right = Screenshot(dir, "viewer.html", "yaw=-0.6", "right");
  ASSERT_FALSE(left.empty());
  ASSERT_FALSE(right.empty());
  const double red_left = left.at<cv::Vec3b>(115, 100)[2], red_right = right.at<cv::Vec3b>(115, 100)[2];
  EXPECT_NEAR(std::abs(red_left - red_right), 2 * alpha * x, 6);
  EXPECT_NEAR(red_left + red_right, 2 * alpha * 0.5, 6);
  for (const cv::Mat* shot : {&left, &right}) EXPECT_NEAR(shot->at<cv::Vec3b>(115, 100)[1], alpha * (0.5 + z * std::cos(0.6)), 4);
}

}  // namespace
}  // namespace sparsenvs
