// Generated scenes: deterministic, readable by the loaders, and geometrically consistent: the
// cameras written with the images see the same surfaces (photo-consistency along a plane sweep).
#include "pipeline/synth.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "io/check.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

SynthOptions Small(const std::string& kind, const fs::path& out, int seed, int width = 64, int height = 48) {
  SynthOptions o;
  o.kind = kind;
  o.out = out.string();
  o.seed = seed;
  o.views = 6;
  o.width = width;
  o.height = height;
  return o;
}

cv::Vec3f Bilinear(const cv::Mat& image, const Eigen::Vector2d& px) {
  cv::Mat patch;
  cv::getRectSubPix(image, cv::Size(1, 1), cv::Point2f(static_cast<float>(px.x() - 0.5), static_cast<float>(px.y() - 0.5)), patch);
  return patch.at<cv::Vec3f>(0, 0);
}

// Sweeps depths along the rays of `count` pixels of view 0 and returns the median, over pixels,
// of the smallest colour disagreement with the other views. Wrong cameras give large values.
double PhotoConsistency(const Scene& scene, int count) {
  std::vector<cv::Mat> images;
  for (const SceneView& v : scene.views) images.push_back(ResizeArea(LoadImageRgb(v.source_image), v.camera.width, v.camera.height));
  const SceneView& ref = scene.views[0];
  std::vector<double> errors;
  for (int i = 0; i < count; ++i) {
    const Eigen::Vector2d px(ref.camera.width * (0.3 + 0.4 * (i % 5) / 4.0), ref.camera.height * (0.3 + 0.4 * (i / 5) / 4.0));
    const cv::Vec3f colour = Bilinear(images[0], px);
    const Eigen::Vector3d ray = ref.cam_from_world.rotation.transpose() * ref.camera.Unproject(px);
    double best = INFINITY;
    for (int k = 0; k <= 400; ++k) {
      const double depth = ref.near + (ref.far - ref.near) * k / 400.0;
      const Eigen::Vector3d point = ref.cam_from_world.centre + depth * ray;
      double error = 0;
      int seen = 0;
      for (size_t v = 1; v < scene.views.size(); ++v) {
        const Eigen::Vector3d in_cam = scene.views[v].cam_from_world * point;
        if (in_cam.z() <= 0) continue;
        const Eigen::Vector2d q = scene.views[v].camera.Project(in_cam);
        if (q.x() < 1 || q.y() < 1 || q.x() > scene.views[v].camera.width - 1 || q.y() > scene.views[v].camera.height - 1) continue;
        error += cv::norm(Bilinear(images[v], q) - colour);
        ++seen;
      }
      if (seen >= 2) best = std::min(best, error / seen);
    }
    errors.push_back(best);
  }
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  return errors[errors.size() / 2];
}

TEST(SynthTest, ForwardScenesAreDeterministicLlffWithConsistentCameras) {
  testing::TempDir dir;
  Synthesize(Small("forward", dir / "a", 3, 128, 96));
  Synthesize(Small("forward", dir / "b", 3, 128, 96));
  Synthesize(Small("forward", dir / "c", 4, 128, 96));
  EXPECT_EQ(testing::Snapshot(dir / "a"), testing::Snapshot(dir / "b"));
  EXPECT_NE(testing::Snapshot(dir / "a"), testing::Snapshot(dir / "c"));
  const Scene scene = LoadLlffScene(dir / "a", 1);
  ASSERT_EQ(scene.views.size(), 6u);
  EXPECT_EQ(scene.kind, SceneKind::kForwardFacing);
  EXPECT_LT(PhotoConsistency(scene, 25), 0.01);
  // The same measure with a camera moved sideways by a tenth of the depth range fails: the test
  // can tell consistent cameras from wrong ones.
  Scene wrong = scene;
  for (size_t v = 1; v < wrong.views.size(); ++v) wrong.views[v].cam_from_world.centre.x() += 0.1 * scene.views[0].far;
  EXPECT_GT(PhotoConsistency(wrong, 25), 0.03);
  EXPECT_THROW(Synthesize(Small("forward", dir / "a", 3, 128, 96)), Error);  // refuses to overwrite a scene
}

TEST(SynthTest, ObjectScenesAreBlenderScenesLookingAtTheOrigin) {
  testing::TempDir dir;
  Synthesize(Small("object", dir / "o", 5));
  const Scene scene = LoadBlenderScene(dir / "o", 64);
  ASSERT_EQ(scene.views.size(), 6u);
  EXPECT_EQ(scene.Split("test").size(), 1u);  // view 0 of every 8
  for (const SceneView& v : scene.views) {
    const Eigen::Vector2d px = v.camera.Project(v.cam_from_world * Eigen::Vector3d::Zero());
    EXPECT_NEAR(px.x(), 32, 1e-6) << v.name;
    EXPECT_NEAR(px.y(), 24, 1e-6) << v.name;  // 64 x 48 images
  }
}

}  // namespace
}  // namespace sparsenvs
