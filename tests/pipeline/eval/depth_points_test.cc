// Depth scored against a reconstruction's points (pipeline/eval/depth_points.h), on a known
// geometry: a model of a tilted plane seen by three cameras, the scene the same cameras in a frame
// turned, moved and scaled by 2.5, and depth maps computed from the plane in the scene's frame.
#include "pipeline/eval/depth_points.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>

#include "io/check.h"

namespace sparsenvs {
namespace {

struct PlaneScene {
  ColmapModel model;
  std::vector<std::pair<std::string, Rigid3>> views;  // the scene's frame
  Camera camera;                                      // the model's, 400 x 300
  Eigen::Vector3d normal;                             // the plane n . X = offset, scene frame
  double offset = 0;
};

// The scene frame: X_scene = s Q X_model + b.
constexpr double kScale = 2.5;
const Eigen::Matrix3d kTurn = Eigen::AngleAxisd(0.5, Eigen::Vector3d(0.3, 1, 0.2).normalized()).toRotationMatrix();
const Eigen::Vector3d kShift(4, -1, 7);

PlaneScene MakePlaneScene() {
  PlaneScene p;
  p.camera.width = 400, p.camera.height = 300, p.camera.fx = p.camera.fy = 350, p.camera.cx = 200, p.camera.cy = 150;
  ColmapCamera colmap_camera = ColmapFromCamera(p.camera, 1);
  p.model.cameras[1] = colmap_camera;
  // Model frame: the plane z + 0.2 x = 5, cameras near the origin looking along +z.
  const Eigen::Vector3d model_normal = Eigen::Vector3d(0.2, 0, 1).normalized();
  const double model_offset = 5 / std::sqrt(1.04);
  const Eigen::Vector3d centres[3] = {{-0.5, 0, 0}, {0, 0.1, 0}, {0.6, -0.1, 0.2}};
  for (uint32_t id = 1; id <= 3; ++id) {
    const Rigid3 pose = LookAt(centres[id - 1], Eigen::Vector3d(0, 0, 5), Eigen::Vector3d(0, -1, 0));
    ColmapImage image;
    image.image_id = id, image.camera_id = 1, image.name = "view" + std::to_string(id) + ".png";
    image.qvec = ColmapQvec(pose), image.tvec = pose.translation();
    p.model.images[id] = image;
    Rigid3 scene_pose;
    scene_pose.rotation = pose.rotation * kTurn.transpose();
    scene_pose.centre = kScale * kTurn * pose.centre + kShift;
    p.views.emplace_back(image.name, scene_pose);
  }
  // Points on the plane on a grid, each observed by every camera that sees it.
  uint64_t next = 1;
  for (double x = -2; x <= 2; x += 0.25)
    for (double y = -1.5; y <= 1.5; y += 0.25) {
      const Eigen::Vector3d X(x, y, (model_offset - model_normal.x() * x) / model_normal.z());
      ColmapPoint3D point;
      point.point3d_id = next;
      point.xyz = X;
      for (auto& [id, image] : p.model.images) {
        const Eigen::Vector3d c = RigidFromColmap(image.qvec, image.tvec) * X;
        const Eigen::Vector2d uv = p.camera.Project(c);
        if (uv.x() < 0 || uv.y() < 0 || uv.x() >= 400 || uv.y() >= 300) continue;
        point.track.push_back({id, static_cast<uint32_t>(image.points2d.size())});
        image.points2d.push_back(uv);
        image.point3d_ids.push_back(next);
      }
      p.model.points3d[next++] = point;
    }
  p.normal = kTurn * model_normal;
  p.offset = kScale * model_offset + p.normal.dot(kShift);
  return p;
}

// The plane's depth at each pixel centre of a w x h image of the view, scene units (independent of
// the scorer: rays through the pixel centres met with the plane in the scene's frame).
cv::Mat PlaneDepth(const PlaneScene& p, const Rigid3& view, int w, int h, double factor) {
  const Camera camera = p.camera.Scaled(w, h);
  cv::Mat depth(h, w, CV_32F);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const Eigen::Vector3d ray = view.rotation.transpose() * camera.Unproject(Eigen::Vector2d(x + 0.5, y + 0.5));
      depth.at<float>(y, x) = static_cast<float>(factor * (p.offset - p.normal.dot(view.centre)) / p.normal.dot(ray));
    }
  return depth;
}

TEST(DepthPointsTest, RecoversTheFramesScaleAndScoresDepthAgainstThePoints) {
  const PlaneScene p = MakePlaneScene();
  const DepthReference reference = MakeDepthReference(p.model, p.views, "model");
  EXPECT_NEAR(reference.scale, kScale, 1e-9);
  EXPECT_EQ(reference.shared_views, 3);
  for (const auto& [name, pose] : p.views) {
    // At full resolution and at a quarter: nearest pixels on a tilted plane are off by well under 1 %.
    for (int w : {400, 100}) {
      const DepthScore exact = ScoreDepth(reference, name, PlaneDepth(p, pose, w, w * 3 / 4, 1.0));
      EXPECT_GT(exact.points, 100) << name;
      EXPECT_LT(exact.median_abs_rel, 0.005) << name << " at " << w;
      EXPECT_EQ(exact.within_10_percent, 1.0);
    }
    const DepthScore far = ScoreDepth(reference, name, PlaneDepth(p, pose, 400, 300, 1.05));
    EXPECT_NEAR(far.median_abs_rel, 0.05, 0.002);
    EXPECT_EQ(far.within_10_percent, 1.0);
    const DepthScore wrong = ScoreDepth(reference, name, PlaneDepth(p, pose, 400, 300, 0.8));
    EXPECT_NEAR(wrong.median_abs_rel, 0.2, 0.002);
    EXPECT_EQ(wrong.within_10_percent, 0.0);
  }
  // Rendered depth that is not there (0, NaN) scores no point; a view the model lacks scores none.
  cv::Mat holes = PlaneDepth(p, p.views[0].second, 400, 300, 1.0);
  holes.rowRange(0, 150).setTo(0);
  holes.rowRange(150, 300).setTo(std::nanf(""));
  EXPECT_EQ(ScoreDepth(reference, p.views[0].first, holes).points, 0);
  EXPECT_EQ(ScoreDepth(reference, "other.png", holes).points, 0);
  // Pooled: every point of every view.
  const DepthScore a = ScoreDepth(reference, p.views[0].first, PlaneDepth(p, p.views[0].second, 400, 300, 1.05));
  const DepthScore b = ScoreDepth(reference, p.views[1].first, PlaneDepth(p, p.views[1].second, 400, 300, 0.8));
  const DepthScore pooled = PoolDepthScores({a, b});
  EXPECT_EQ(pooled.points, a.points + b.points);
  EXPECT_NEAR(pooled.within_10_percent, static_cast<double>(a.points) / pooled.points, 1e-12);
}

TEST(DepthPointsTest, RefusesAModelThatSharesTooFewViewsOrNoSpread) {
  PlaneScene p = MakePlaneScene();
  auto views = p.views;
  for (auto& v : views) v.first = "renamed_" + v.first;
  views[0].first = p.views[0].first;
  EXPECT_THROW(MakeDepthReference(p.model, views, "model"), Error);
  for (auto& [id, image] : p.model.images) image.tvec = -RigidFromColmap(image.qvec, Eigen::Vector3d::Zero()).rotation * Eigen::Vector3d(1, 2, 3);
  try {
    MakeDepthReference(p.model, p.views, "sparse/0");
    ADD_FAILURE() << "coincident centres accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("sparse/0"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace sparsenvs
