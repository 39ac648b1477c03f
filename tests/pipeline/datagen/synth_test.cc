// Generated scenes: deterministic, readable by the loaders, and geometrically consistent: the
// cameras written with the images see the same surfaces (photo-consistency along a plane sweep).
#include "pipeline/datagen/synth.h"

#include <gtest/gtest.h>

#include <numeric>
#include <opencv2/imgcodecs.hpp>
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

// The centres of a 5 x 5 grid over the middle 40 % of a view.
std::vector<Eigen::Vector2d> CentralGrid(const Camera& camera) {
  std::vector<Eigen::Vector2d> pixels;
  for (int i = 0; i < 25; ++i) pixels.emplace_back(camera.width * (0.3 + 0.4 * (i % 5) / 4.0), camera.height * (0.3 + 0.4 * (i / 5) / 4.0));
  return pixels;
}

// Sweeps depths along the rays of the given pixels of view 0 and returns the median, over pixels,
// of the smallest colour disagreement with the other views. Wrong cameras give large values.
// `agreeing` > 0 averages only the views that agree best, that many (views around an object do
// not all see the point: some see the part in front of it).
double PhotoConsistency(const Scene& scene, const std::vector<Eigen::Vector2d>& pixels, int agreeing = 0) {
  std::vector<cv::Mat> images;
  for (const SceneView& v : scene.views) images.push_back(ResizeArea(LoadImageRgb(v.source_image), v.camera.width, v.camera.height));
  const SceneView& ref = scene.views[0];
  std::vector<double> errors;
  for (const Eigen::Vector2d& px : pixels) {
    const cv::Vec3f colour = Bilinear(images[0], px);
    const Eigen::Vector3d ray = ref.cam_from_world.rotation.transpose() * ref.camera.Unproject(px);
    double best = INFINITY;
    for (int k = 0; k <= 400; ++k) {
      const double depth = ref.near + (ref.far - ref.near) * k / 400.0;
      const Eigen::Vector3d point = ref.cam_from_world.centre + depth * ray;
      std::vector<double> disagreements;
      for (size_t v = 1; v < scene.views.size(); ++v) {
        const Eigen::Vector3d in_cam = scene.views[v].cam_from_world * point;
        if (in_cam.z() <= 0) continue;
        const Eigen::Vector2d q = scene.views[v].camera.Project(in_cam);
        if (q.x() < 1 || q.y() < 1 || q.x() > scene.views[v].camera.width - 1 || q.y() > scene.views[v].camera.height - 1) continue;
        disagreements.push_back(cv::norm(Bilinear(images[v], q) - colour));
      }
      if (disagreements.size() < 2) continue;
      const size_t used = agreeing > 0 ? std::min<size_t>(agreeing, disagreements.size()) : disagreements.size();
      std::partial_sort(disagreements.begin(), disagreements.begin() + used, disagreements.end());
      best = std::min(best, std::accumulate(disagreements.begin(), disagreements.begin() + used, 0.0) / used);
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
  EXPECT_LT(PhotoConsistency(scene, CentralGrid(scene.views[0].camera)), 0.01);
  // The same measure with a camera moved sideways by a tenth of the depth range fails: the test
  // can tell consistent cameras from wrong ones.
  Scene wrong = scene;
  for (size_t v = 1; v < wrong.views.size(); ++v) wrong.views[v].cam_from_world.centre.x() += 0.1 * scene.views[0].far;
  EXPECT_GT(PhotoConsistency(wrong, CentralGrid(scene.views[0].camera)), 0.03);
  EXPECT_THROW(Synthesize(Small("forward", dir / "a", 3, 128, 96)), Error);  // refuses to overwrite a scene
}

// Shadows only take light away: the same scene with --shadows has the same cameras, bounds and
// silhouettes, no pixel brighter, and a share of its surface darker, neither none (no shadows
// cast) nor most of it (self-shadowing "acne" on lit faces). A shadow belongs to the surface, so
// the views stay photo-consistent.
TEST(SynthTest, ShadowsDarkenPartOfTheSceneAndKeepItsGeometry) {
  testing::TempDir dir;
  for (const std::string kind : {"forward", "assembly"}) {
    SCOPED_TRACE(kind);
    SynthOptions o = Small(kind, dir / (kind + "_lit"), 3, 128, 96);
    Synthesize(o);
    o.out = (dir / (kind + "_shadowed")).string();
    o.shadows = true;
    Synthesize(o);
    const bool forward = kind == "forward";
    const auto load = [&](const std::string& name) { return forward ? LoadLlffScene(dir / name, 1) : LoadBlenderScene(dir / name, 128); };
    const Scene lit = load(kind + "_lit"), shadowed = load(kind + "_shadowed");
    ASSERT_EQ(lit.views.size(), shadowed.views.size());
    int covered = 0, darker = 0, brighter = 0;
    for (size_t v = 0; v < lit.views.size(); ++v) {
      EXPECT_TRUE(lit.views[v].cam_from_world.centre.isApprox(shadowed.views[v].cam_from_world.centre)) << v;
      EXPECT_EQ(lit.views[v].near, shadowed.views[v].near) << v;
      EXPECT_EQ(lit.views[v].far, shadowed.views[v].far) << v;
      const cv::Mat a = cv::imread(lit.views[v].source_image.string(), cv::IMREAD_UNCHANGED);
      const cv::Mat b = cv::imread(shadowed.views[v].source_image.string(), cv::IMREAD_UNCHANGED);
      ASSERT_EQ(a.type(), b.type());
      ASSERT_EQ(a.size(), b.size());
      for (int y = 0; y < a.rows; ++y)
        for (int x = 0; x < a.cols; ++x) {
          const uchar* pa = a.ptr<uchar>(y) + x * a.channels();
          const uchar* pb = b.ptr<uchar>(y) + x * b.channels();
          if (a.channels() == 4) {
            ASSERT_EQ(pa[3], pb[3]) << "alpha differs in view " << v << " at " << x << ", " << y;
            if (pa[3] < 255) continue;
          }
          ++covered;
          bool any_darker = false;
          for (int c = 0; c < 3; ++c) {
            brighter += pb[c] > pa[c];
            any_darker |= pb[c] + 8 < pa[c];
          }
          darker += any_darker;
        }
    }
    EXPECT_EQ(brighter, 0);
    ASSERT_GT(covered, 1000);
    EXPECT_GT(darker, 0.01 * covered);
    EXPECT_LT(darker, 0.5 * covered);
    if (forward) {
      EXPECT_LT(PhotoConsistency(shadowed, CentralGrid(shadowed.views[0].camera)), 0.01);
    }
  }
  SynthOptions furniture = Small("object", dir / "furniture", 0);
  furniture.source = "furniture";
  furniture.shadows = true;
  try {  // the furniture renderer has its own shading
    furniture.Check();
    ADD_FAILURE() << "--shadows with --source furniture was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--shadows"), std::string::npos) << e.what();
  }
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

// Silhouette consistency: the share of `pixels` of view 0 whose ray holds a point, between near
// and far, that every other view sees inside the object's silhouette (alpha above a half) or
// outside its frame. Right cameras give 1 whatever occludes what; wrong ones cut rays off.
double SilhouetteConsistency(const Scene& scene, const std::vector<cv::Mat>& alphas, const std::vector<Eigen::Vector2d>& pixels) {
  const SceneView& ref = scene.views[0];
  int consistent = 0;
  for (const Eigen::Vector2d& px : pixels) {
    const Eigen::Vector3d ray = ref.cam_from_world.rotation.transpose() * ref.camera.Unproject(px);
    bool found = false;
    for (int k = 0; k <= 800 && !found; ++k) {
      const Eigen::Vector3d point = ref.cam_from_world.centre + (ref.near + (ref.far - ref.near) * k / 800.0) * ray;
      found = true;
      for (size_t v = 1; v < scene.views.size() && found; ++v) {
        const Eigen::Vector3d in_cam = scene.views[v].cam_from_world * point;
        const Eigen::Vector2d q = scene.views[v].camera.Project(in_cam);
        const int x = static_cast<int>(std::floor(q.x())), y = static_cast<int>(std::floor(q.y()));
        if (in_cam.z() <= 0 || x < 0 || y < 0 || x >= alphas[v].cols || y >= alphas[v].rows) continue;
        found = alphas[v].at<uchar>(y, x) > 127;
      }
    }
    consistent += found;
  }
  return static_cast<double>(consistent) / pixels.size();
}

TEST(SynthTest, AssembliesAreDeterministicBlenderScenesOfPartsWithConsistentCameras) {
  testing::TempDir dir;
  SynthOptions o = Small("assembly", dir / "a", 2, 96, 96);
  o.views = 8;
  Synthesize(o);
  o.out = (dir / "b").string();
  Synthesize(o);
  o.out = (dir / "object").string();
  o.kind = "object";
  Synthesize(o);
  EXPECT_EQ(testing::Snapshot(dir / "a"), testing::Snapshot(dir / "b"));
  EXPECT_NE(testing::Snapshot(dir / "a"), testing::Snapshot(dir / "object"));
  const Scene scene = LoadBlenderScene(dir / "a", 96);
  ASSERT_EQ(scene.views.size(), 8u);
  // The object covers part of every view and leaves background around it.
  std::vector<cv::Mat> alphas;
  for (const SceneView& v : scene.views) {
    const cv::Mat rgba = cv::imread(v.source_image.string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(rgba.channels(), 4) << v.name;
    ASSERT_EQ(rgba.cols, v.camera.width) << v.name;
    std::vector<cv::Mat> channels;
    cv::split(rgba, channels);
    alphas.push_back(channels[3]);
    const double coverage = cv::mean(channels[3])[0] / 255;
    EXPECT_GT(coverage, 0.03) << v.name;
    EXPECT_LT(coverage, 0.7) << v.name;
  }
  // View 0's pixels well inside the silhouette: white background agrees with white background at
  // any depth, so photo-consistency is measured on the object alone.
  const cv::Mat& alpha = alphas[0];
  std::vector<Eigen::Vector2d> covered;
  for (int y = 8; y < alpha.rows - 8; y += 3)
    for (int x = 8; x < alpha.cols - 8; x += 3)
      if (alpha.at<uchar>(y, x) == 255 && alpha.at<uchar>(y - 2, x) == 255 && alpha.at<uchar>(y + 2, x) == 255 &&
          alpha.at<uchar>(y, x - 2) == 255 && alpha.at<uchar>(y, x + 2) == 255)
        covered.emplace_back(x + 0.5, y + 0.5);
  ASSERT_GE(covered.size(), 20u);
  EXPECT_LT(PhotoConsistency(scene, covered, 3), 0.01);
  // Silhouettes are measured on every pixel the object covers: those near its edges and on thin
  // parts are the ones wrong cameras cut off.
  std::vector<Eigen::Vector2d> inside;
  for (int y = 0; y < alpha.rows; ++y)
    for (int x = 0; x < alpha.cols; ++x)
      if (alpha.at<uchar>(y, x) == 255) inside.emplace_back(x + 0.5, y + 0.5);
  EXPECT_GT(SilhouetteConsistency(scene, alphas, inside), 0.99);
  // Cameras moved by a sixth of the object's size, each its own way: rays from more than one covered
  // pixel in twenty no longer meet every silhouette.
  Scene wrong = scene;
  for (size_t v = 1; v < wrong.views.size(); ++v) wrong.views[v].cam_from_world.centre += 0.25 * Eigen::Vector3d(std::cos(2.0 * v), std::sin(2.0 * v), 0.5);
  EXPECT_LT(SilhouetteConsistency(wrong, alphas, inside), 0.95);
}

}  // namespace
}  // namespace sparsenvs
