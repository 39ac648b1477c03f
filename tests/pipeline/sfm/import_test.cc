// import-transforms on a fisheye capture: the photos are undistorted to the pinhole of the same
// focal and centre. The reference is OpenCV's fisheye model written out here (theta = atan(r),
// theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)), not OpenCV's code: blobs
// painted where the fisheye sees chosen pinhole pixels must come out at those pixels.
#include "pipeline/sfm/import.h"

#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "io/atomic_file.h"
#include "io/image_io.h"
#include "io/scene.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

namespace lens {  // the fisheye's intrinsics (names apart from the other sfm tests': one unity build)
constexpr double f = 70, cx = 80, cy = 60;
constexpr double k[4] = {0.08, -0.03, 0.01, -0.002};
}  // namespace lens

// Where the fisheye photo shows what the pinhole sees at pixel (u, v).
cv::Point2d FisheyePixel(double u, double v) {
  const double x = (u - lens::cx) / lens::f, y = (v - lens::cy) / lens::f, r = std::hypot(x, y);
  if (r == 0) return {lens::cx, lens::cy};
  const double t = std::atan(r), t2 = t * t;
  const double td = t * (1 + lens::k[0] * t2 + lens::k[1] * t2 * t2 + lens::k[2] * t2 * t2 * t2 + lens::k[3] * t2 * t2 * t2 * t2);
  return {lens::f * x * td / r + lens::cx, lens::f * y * td / r + lens::cy};
}

// The brightness-weighted centre of `image` (one channel of a float RGB image) within `radius` of `near`.
cv::Point2d Centroid(const cv::Mat& image, cv::Point2d near, int radius) {
  double w = 0, sx = 0, sy = 0;
  for (int y = static_cast<int>(near.y) - radius; y <= static_cast<int>(near.y) + radius; ++y)
    for (int x = static_cast<int>(near.x) - radius; x <= static_cast<int>(near.x) + radius; ++x) {
      const double value = image.at<cv::Vec3f>(y, x)[1];
      w += value, sx += value * x, sy += value * y;
    }
  return {sx / w, sy / w};
}

TEST(ImportTest, FisheyePhotosAreUndistortedToThePinholeOfTheirFocal) {
  testing::TempDir dir;
  fs::create_directories(dir / "images");
  const std::vector<cv::Point2d> pinhole = {{30, 25}, {130, 25}, {80, 60}, {30, 95}, {130, 95}, {55, 45}};
  // Gaussian blobs (sigma 1.2 px) centred where the fisheye sees each pinhole pixel.
  cv::Mat photo(120, 160, CV_32FC3, cv::Scalar::all(0));
  for (int y = 0; y < photo.rows; ++y)
    for (int x = 0; x < photo.cols; ++x) {
      double value = 0;
      for (const cv::Point2d& p : pinhole) {
        const cv::Point2d f = FisheyePixel(p.x, p.y);
        value += std::exp(-((x - f.x) * (x - f.x) + (y - f.y) * (y - f.y)) / (2 * 1.2 * 1.2));
      }
      photo.at<cv::Vec3f>(y, x) = cv::Vec3f::all(static_cast<float>(std::min(1.0, value)));
    }
  std::vector<json> frames;
  for (int i = 0; i < 3; ++i) {
    const std::string name = "images/f" + std::to_string(i) + ".png";
    SaveImageRgb(dir / name, photo);
    json m = {{1, 0, 0, 0.2 * i}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}};  // side by side, looking down -z (OpenGL)
    frames.push_back({{"file_path", name}, {"transform_matrix", m}});
  }
  const json j = {{"camera_model", "OPENCV_FISHEYE"}, {"fl_x", lens::f}, {"fl_y", lens::f}, {"cx", lens::cx}, {"cy", lens::cy}, {"w", 160}, {"h", 120},
                  {"k1", lens::k[0]}, {"k2", lens::k[1]}, {"k3", lens::k[2]}, {"k4", lens::k[3]}, {"frames", frames}};
  WriteFileAtomic(dir / "transforms.json", j.dump());
  ImportTransformsOptions o;
  o.file = (dir / "transforms.json").string();
  o.workspace = (dir / "ws").string();
  o.near = 1, o.far = 10;
  ::testing::internal::CaptureStderr();
  const Scene scene = ImportTransforms(o);
  const std::string notice = ::testing::internal::GetCapturedStderr();
  EXPECT_NE(notice.find("3 fisheye photos"), std::string::npos) << notice;
  ASSERT_EQ(scene.views.size(), 3u);
  const Scene stored = ReadSceneJson(dir / "ws/scene/cameras.json");
  for (const SceneView& v : stored.views) {
    EXPECT_EQ(v.camera.fx, lens::f);
    EXPECT_EQ(v.camera.distortion, (std::array<double, 4>{0, 0, 0, 0}));
  }
  const cv::Mat undistorted = LoadImageRgb(dir / "ws/images/f1.png");
  ASSERT_EQ(undistorted.size(), cv::Size(160, 120));
  for (const cv::Point2d& p : pinhole) {
    const cv::Point2d found = Centroid(undistorted, p, 4);
    EXPECT_NEAR(found.x, p.x, 0.25) << p;
    EXPECT_NEAR(found.y, p.y, 0.25) << p;
    // and the fisheye had it elsewhere (but at the centre), so a plain copy would fail
    if (p != cv::Point2d(lens::cx, lens::cy)) EXPECT_GT(cv::norm(FisheyePixel(p.x, p.y) - p), 1.0) << p;
  }
}

}  // namespace
}  // namespace sparsenvs
