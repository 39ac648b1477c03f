// What a fine-tune adds to its views: held-out patches, and sfm points carried into the workspace's
// frame, checked on points placed at known pixels and depths through a known similarity.
#include "pipeline/stages/finetune_data.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <nlohmann/json.hpp>

#include "io/atomic_file.h"
#include "io/colmap_model.h"
#include "model/renderer.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/tensor_bridge.h"
#include "pipeline/train/few_view_losses.h"
#include "pipeline/train/train.h"
#include "tests/pipeline/stages/workspace_fixture.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

TEST(FinetuneDataTest, HeldOutPatchesLieInsideTheImageDifferPerViewAndLeaveTheRestTrainable) {
  const int width = 40, height = 30;
  for (int n : {2, 3, 5}) {
    std::set<std::pair<int, int>> corners;
    for (int k = 0; k < n; ++k) {
      const cv::Rect r = HeldOutPatch(k, n, width, height, 0.25);
      EXPECT_EQ(r.width, 10);
      EXPECT_EQ(r.height, 8);  // round(7.5)
      EXPECT_GE(r.x, 0);
      EXPECT_GE(r.y, 0);
      EXPECT_LE(r.x + r.width, width);
      EXPECT_LE(r.y + r.height, height);
      corners.insert({r.x, r.y});
    }
    EXPECT_EQ(corners.size(), static_cast<size_t>(n));
  }
  TrainingScene scene;
  for (int k = 0; k < 3; ++k) {
    TrainingView v;
    v.camera.width = width, v.camera.height = height;
    scene.views.push_back(v);
  }
  HoldOutPatches(&scene, 0.25);
  for (int k = 0; k < 3; ++k) {
    const cv::Rect r = HeldOutPatch(k, 3, width, height, 0.25);
    const torch::Tensor t = scene.views[k].supervision.trainable;
    ASSERT_EQ(t.size(0), width * height - r.area());
    const torch::Tensor x = t.remainder(width), y = torch::div(t, width, "floor");
    const torch::Tensor inside = (x >= r.x) & (x < r.x + r.width) & (y >= r.y) & (y < r.y + r.height);
    EXPECT_EQ(inside.sum().item<int64_t>(), 0);
    EXPECT_EQ(std::get<0>(torch::_unique(t)).size(0), t.size(0));
  }
}

// The fixture's imported scene, its training views, and an sfm model of them written in a frame
// that normalization.json maps to the scene's by a known similarity x_scene = s R x_model + t.
struct ModelFixture {
  fixtures::Fixture f;
  Workspace ws{f.ws};
  TrainingScene scene;
  std::string test_view;
  double s = 2.5;
  Eigen::Matrix3d R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  Eigen::Vector3d t{0.4, -1, 2};
  ColmapModel model;

  ModelFixture() {
    const TrainingScene all = WorkspaceScene(ws, 32);
    for (const TrainingView& v : all.views)
      if (v.split == "train") scene.views.push_back(v);
    scene.kind = all.kind;
    const TrainingView& test = all.views[ViewsOfSplit(all, "test").front()];
    test_view = test.name;
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topLeftCorner<3, 3>() = s * R;
    m.topRightCorner<3, 1>() = t;
    json rows = json::array();
    for (int r = 0; r < 4; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
    WriteFileAtomic(ws.NormalizationPath(), json{{"scene_from_colmap", rows}, {"scale", s}}.dump());
    const Camera& c = scene.views[0].camera;
    model.cameras[1] = {1, 1, static_cast<uint64_t>(c.width), static_cast<uint64_t>(c.height), {c.fx, c.fy, c.cx, c.cy}};
    auto add_image = [&](const std::string& name, const Rigid3& scene_pose) {
      Rigid3 pose;  // the same camera in the model's frame: centre S^-1(c), rotation R_cam R
      pose.rotation = scene_pose.rotation * R;
      pose.centre = R.transpose() * (scene_pose.centre - t) / s;
      const uint32_t id = static_cast<uint32_t>(model.images.size() + 1);
      model.images[id] = {id, ColmapQvec(pose), pose.translation(), 1, name, {}, {}};
    };
    for (const TrainingView& v : scene.views) add_image(v.name, v.cam_from_world);
    add_image(test_view, test.cam_from_world);
  }
  uint32_t ImageId(const std::string& name) const {
    for (const auto& [id, image] : model.images)
      if (image.name == name) return id;
    return 0;
  }
  // A point given in the scene's frame, written in the model's, seen by these images.
  void AddPoint(const Eigen::Vector3d& x_scene, const std::vector<std::string>& seen_by, double error) {
    ColmapPoint3D p;
    p.point3d_id = model.points3d.size() + 1;
    p.xyz = R.transpose() * (x_scene - t) / s;
    p.error = error;
    for (const std::string& name : seen_by) {
      ColmapImage& image = model.images[ImageId(name)];
      p.track.push_back({image.image_id, static_cast<uint32_t>(image.points2d.size())});
      image.points2d.emplace_back(1, 1);
      image.point3d_ids.push_back(p.point3d_id);
    }
    model.points3d[p.point3d_id] = p;
  }
  void Write() {
    fs::create_directories(ws.SparseDir());
    WriteColmapModelText(model, ws.SparseDir());
  }
  // The scene point at pixel centre (u, v) of view k at camera depth z.
  Eigen::Vector3d Unproject(int k, double u, double v, double z) const {
    const TrainingView& view = scene.views[k];
    const Eigen::Vector3d ray((u - view.camera.cx) / view.camera.fx, (v - view.camera.cy) / view.camera.fy, 1);
    return view.cam_from_world.rotation.transpose() * (z * ray) + view.cam_from_world.centre;
  }
};

TEST(FinetuneDataTest, SfmPointsLandAtTheirPixelsAndDepthsInTheWorkspacesFrame) {
  ModelFixture m;
  const TrainingView& a = m.scene.views[0];
  const double z = std::sqrt(a.near * a.far);
  const std::string va = m.scene.views[0].name, vb = m.scene.views[1].name, vc = m.scene.views[2].name;
  m.AddPoint(m.Unproject(0, 10.5, 7.5, z), {va, vb}, 1.0);           // two views, 1 px: confidence 0.5 / 2
  m.AddPoint(m.Unproject(0, 20.5, 12.5, z * 1.1), {va, vb, vc}, 0);  // three views, 0 px: confidence 1
  m.AddPoint(m.Unproject(0, 5.5, 5.5, z), {va, m.test_view}, 0);     // one source view and a registered photo: left out
  m.Write();
  const SfmPoints got = AttachSfmPoints(m.ws, &m.scene);
  EXPECT_TRUE(got.fallback.empty()) << got.fallback;
  EXPECT_EQ(got.points, 2);
  EXPECT_EQ(got.observations, 5);
  const ViewSupervision& s = a.supervision;
  ASSERT_EQ(s.point_pixels.size(0), 2);
  const int w = a.camera.width;
  EXPECT_EQ(s.point_pixels[0].item<int64_t>(), 7 * w + 10);
  EXPECT_EQ(s.point_pixels[1].item<int64_t>(), 12 * w + 20);
  EXPECT_NEAR(s.point_depths[0].item<double>(), z, 1e-5 * z);
  EXPECT_NEAR(s.point_depths[1].item<double>(), 1.1 * z, 1e-5 * z);
  EXPECT_NEAR(s.point_weights[0].item<double>(), 0.25, 1e-6);
  EXPECT_NEAR(s.point_weights[1].item<double>(), 1.0, 1e-6);
  // In another view the depth is that view's camera depth of the same scene point.
  const TrainingView& b = m.scene.views[1];
  ASSERT_EQ(b.supervision.point_depths.size(0), 2);
  const double zb = (b.cam_from_world * m.Unproject(0, 10.5, 7.5, z)).z();
  EXPECT_NEAR(b.supervision.point_depths[0].item<double>(), zb, 1e-5 * zb);
  EXPECT_EQ(m.scene.views[2].supervision.point_depths.size(0), 1);

  // A held-out patch keeps its points out: hold out the patch over the second point's pixel.
  ModelFixture h;
  const cv::Rect patch = HeldOutPatch(0, static_cast<int>(h.scene.views.size()), w, a.camera.height, 0.25);
  const double u = patch.x + 0.5, v = patch.y + 0.5;
  h.AddPoint(h.Unproject(0, u, v, z), {h.scene.views[0].name, h.scene.views[1].name}, 0);
  h.Write();
  HoldOutPatches(&h.scene, 0.25);
  AttachSfmPoints(h.ws, &h.scene);
  EXPECT_EQ(h.scene.views[0].supervision.point_pixels.size(0), 0);
}

TEST(FinetuneDataTest, NoModelOrNoUsablePointFallsBackAndABrokenModelIsAnErrorNamingItsFile) {
  ModelFixture m;
  EXPECT_NE(AttachSfmPoints(m.ws, &m.scene).fallback.find("no sfm model"), std::string::npos);
  const TrainingView& a = m.scene.views[0];
  m.AddPoint(m.Unproject(0, 10.5, 7.5, -std::sqrt(a.near * a.far)), {a.name, m.scene.views[1].name}, 0);  // behind both cameras
  m.Write();
  const SfmPoints behind = AttachSfmPoints(m.ws, &m.scene);
  EXPECT_NE(behind.fallback.find("none of its 1 points"), std::string::npos) << behind.fallback;
  EXPECT_FALSE(a.supervision.point_pixels.defined());
  // A NaN coordinate in points3D.txt.
  std::string text = ReadFile(m.ws.SparseDir() / "points3D.txt");
  const size_t line = text.find("\n1 ");
  ASSERT_NE(line, std::string::npos);
  text.replace(line + 3, text.find(' ', line + 3) - (line + 3), "nan");
  WriteFileAtomic(m.ws.SparseDir() / "points3D.txt", text);
  testing::ExpectError([&] { AttachSfmPoints(m.ws, &m.scene); }, "points3D.txt");
}

// Depth supervision pulls the rendered depth towards the points: sfm points on a plane at a depth
// the tiny random network does not render, seen by four views, a short fine-tune on those four with
// the depth term weighted up, and the depth error at view 0's points before and after (rendered
// from the other three).
TEST(FinetuneDataTest, DepthFromPointsMovesTheRenderedDepthTowardsThem) {
  ModelFixture m;
  const TrainingView& a = m.scene.views[0];
  const double z = a.near + 0.3 * (a.far - a.near);
  std::vector<std::string> four;
  for (int k = 0; k < 4; ++k) four.push_back(m.scene.views[k].name);
  for (int y = 2; y < a.camera.height - 2; y += 3)
    for (int x = 2; x < a.camera.width - 2; x += 3) m.AddPoint(m.Unproject(0, x + 0.5, y + 0.5, z), four, 0);
  m.Write();
  ASSERT_TRUE(AttachSfmPoints(m.ws, &m.scene).fallback.empty());
  m.scene.views.resize(4);
  for (const TrainingView& v : m.scene.views) ASSERT_GT(v.supervision.point_pixels.size(0), 10) << v.name;
  const torch::Tensor pixels = a.supervision.point_pixels, target = a.supervision.point_depths;
  std::vector<int> all;
  for (size_t i = 0; i < m.scene.views.size(); ++i) all.push_back(static_cast<int>(i));
  auto depth_error = [&](const std::string& weights) {
    torch::NoGradGuard no_grad;
    const Checkpoint c = LoadCheckpoint(weights);
    Network network = NetworkFromCheckpoint(c, weights);
    network->eval();
    const SourceViews s = EncodeSources(network, m.scene, NearestViews(m.scene, 0, all, 3));
    const auto [near, far] = RayRange(a);
    const RayBatch rays = PixelRays(a.tensors, SamplePixels(a, pixels).pixels, near, far);
    RenderOptions o;
    o.coarse_samples = c.config.coarse_samples, o.fine_samples = c.config.fine_samples;
    const torch::Tensor depth = RenderRays(network, s, rays, o).best().depth;
    return (DepthCoordinate(depth, near, far, true) - DepthCoordinate(target, near, far, true)).abs().mean().item<double>();
  };
  TrainOptions t;
  t.out = (m.f.dir / "tuned").string();
  t.steps = 100;
  t.batch_rays = 8;
  t.depth_rays = 32;
  t.depth_weight = 20;
  t.lr = 1e-3, t.lr_end = 1e-3;
  t.min_views = t.max_views = 3;
  t.log_every = t.checkpoint_every = 10;
  t.validate_every = 1 << 30;
  t.init_checkpoint = m.f.ckpt;
  TrainOnScenes(t, {m.scene}, {});
  const double before = depth_error(m.f.ckpt), after = depth_error(t.out + "/latest.ckpt");
  EXPECT_LT(after, 0.5 * before) << "before " << before << ", after " << after;
}

}  // namespace
}  // namespace sparsenvs
