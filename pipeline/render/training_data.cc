#include "pipeline/render/training_data.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "io/check.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"

namespace sparsenvs {
namespace fs = std::filesystem;

Scene ReadAnyScene(const fs::path& dir, ImageCheck check) {
  if (fs::exists(dir / "poses_bounds.npy")) return LoadLlffScene(dir, DetectLlffFactor(dir), check);
  if (fs::exists(dir / "transforms_train.json")) return LoadBlenderScene(dir, 400, check);
  if (fs::exists(dir / "transforms.json")) return LoadTransformsScene(dir / "transforms.json", check);
  throw Error(Msg() << dir.string() << ": not a scene folder (no poses_bounds.npy, transforms_train.json or transforms.json)");
}

namespace {


// Undistorts (when the camera has distortion) and resizes a decoded file to `size`.
cv::Mat PrepareImage(cv::Mat rgb, const Camera& file_camera, const cv::Size& size) {
  if (file_camera.has_distortion()) {
    cv::Mat k, undistorted;
    cv::eigen2cv(file_camera.K(), k);
    cv::undistort(rgb, undistorted, k, std::vector<double>(file_camera.distortion.begin(), file_camera.distortion.end()), k);
    rgb = undistorted;
  }
  return ResizeArea(rgb, size.width, size.height);
}

// Every image of a scene has the first one's size (eager loads check each file, lazy ones on use).
void CheckSceneImageSize(const fs::path& file, const cv::Size& size, const cv::Size& first) {
  if (size != first) throw Error(Msg() << file.string() << ": image size differs from the scene's first image; sparsenvs needs one size per scene");
}

}  // namespace

cv::Size WorkingSize(int file_width, int file_height, int max_size) {
  const double scale = std::min(1.0, static_cast<double>(max_size) / std::max(file_width, file_height));
  return {static_cast<int>(std::lround(file_width * scale)), static_cast<int>(std::lround(file_height * scale))};
}

torch::Tensor ViewImage(const TrainingView& view) {
  if (view.image.defined()) return view.image;
  cv::Mat rgb = LoadImageRgb(view.source_image);
  CheckSceneImageSize(view.source_image, rgb.size(), {view.file_camera.width, view.file_camera.height});
  return ImageToUint8(PrepareImage(rgb, view.file_camera, {view.camera.width, view.camera.height}));
}

TrainingScene MakeTrainingScene(const Scene& scene, const std::string& name, int max_size, bool lazy) {
  TrainingScene out;
  out.name = name;
  out.kind = scene.kind;
  out.background = scene.background;
  cv::Size file_size;
  for (const SceneView& v : scene.views) {
    cv::Mat rgb;
    // A lazy scene decodes its first image only, for the size.
    if (!lazy || out.views.empty()) {
      rgb = LoadImageRgb(v.source_image);
      if (!out.views.empty()) CheckSceneImageSize(v.source_image, rgb.size(), file_size);
      file_size = rgb.size();
    }
    // source_camera describes the stored images at their reference size; scale it to the file's.
    const Camera file_camera = v.source_camera.Scaled(file_size.width, file_size.height);
    const cv::Size size = WorkingSize(file_size.width, file_size.height, max_size);
    Camera camera = file_camera;
    camera.distortion = {0, 0, 0, 0};
    camera = camera.Scaled(size.width, size.height);
    TrainingView view;
    view.name = v.name;
    view.split = v.split;
    if (lazy) {
      view.source_image = v.source_image;
      view.file_camera = file_camera;
    } else {
      view.image = ImageToUint8(PrepareImage(rgb, file_camera, size));
    }
    view.camera = camera;
    view.cam_from_world = v.cam_from_world;
    view.tensors = ToTensors(camera, v.cam_from_world);
    view.near = v.near;
    view.far = v.far;
    out.views.push_back(std::move(view));
  }
  return out;
}

TrainingScene LoadTrainingScene(const fs::path& dir, int max_size, bool lazy) {
  return MakeTrainingScene(ReadAnyScene(dir, ImageCheck::kHeader), dir.filename().string(), max_size, lazy);
}

TrainingView MirroredView(const TrainingView& view) {
  TrainingView m = view;
  m.image = ViewImage(view).flip({2}).contiguous();
  m.source_image.clear();
  m.camera = MirroredCamera(view.camera);
  m.cam_from_world = MirroredPose(view.cam_from_world);
  m.tensors = ToTensors(m.camera, m.cam_from_world);
  m.supervision = {};
  return m;
}

Camera MirroredCamera(const Camera& camera) {
  Camera m = camera;
  m.cx = camera.width - camera.cx;
  return m;
}

Rigid3 MirroredPose(const Rigid3& cam_from_world) {
  // x_cam = R (X - c) becomes S x_cam = (S R S) (S X - S c) with S = diag(-1, 1, 1).
  const Eigen::Matrix3d s = Eigen::Vector3d(-1, 1, 1).asDiagonal();
  Rigid3 m = cam_from_world;
  m.rotation = s * cam_from_world.rotation * s;
  m.centre = s * cam_from_world.centre;
  return m;
}

std::pair<double, double> RayRange(const TrainingView& view) { return {0.9 * view.near, 1.1 * view.far}; }

namespace {

// How far view b is from view a by `by` (resolved from the scene's kind when kBySceneKind).
double ViewDistance(const TrainingScene& scene, int a, int b, Nearness by) {
  if (by == Nearness::kBySceneKind) by = scene.kind == SceneKind::kForwardFacing ? Nearness::kCentreDistance : Nearness::kViewAngle;
  const Rigid3& t = scene.views[a].cam_from_world;
  const Rigid3& p = scene.views[b].cam_from_world;
  return by == Nearness::kCentreDistance ? (p.centre - t.centre).norm()
                                         : std::acos(std::clamp(p.ViewDirection().dot(t.ViewDirection()), -1.0, 1.0));
}

}  // namespace

std::vector<int> NearestViews(const TrainingScene& scene, int target, const std::vector<int>& candidates, int count, Nearness by) {
  std::vector<std::pair<double, int>> scored;
  for (int c : candidates)
    if (c != target) scored.emplace_back(ViewDistance(scene, target, c, by), c);
  std::sort(scored.begin(), scored.end());
  std::vector<int> out;
  for (int i = 0; i < std::min<int>(count, scored.size()); ++i) out.push_back(scored[i].second);
  return out;
}

std::vector<int> DrawSources(const TrainingScene& scene, int target, int count, int pool_factor_max, at::Generator& generator) {
  const int n = static_cast<int>(scene.views.size());
  const int factor = pool_factor_max > 2 ? 2 + static_cast<int>(torch::randint(pool_factor_max - 1, {1}, generator, torch::kLong).item<int64_t>()) : 2;
  std::vector<int> all(n);
  for (int i = 0; i < n; ++i) all[i] = i;
  const std::vector<int> nearest = NearestViews(scene, target, all, std::min(n - 1, factor * count));
  const torch::Tensor order = torch::randperm(static_cast<int64_t>(nearest.size()), generator, torch::kLong);
  std::vector<int> sources;
  for (int i = 0; i < count; ++i) sources.push_back(nearest[order[i].item<int64_t>()]);
  return sources;
}

std::vector<int> SpreadSources(const TrainingScene& scene, int target, int count, at::Generator& generator) {
  const int n = static_cast<int>(scene.views.size());
  std::vector<int> others;
  for (int i = 0; i < n; ++i)
    if (i != target) others.push_back(i);
  count = std::min<int>(count, others.size());
  const torch::Tensor order = torch::randperm(static_cast<int64_t>(others.size()), generator, torch::kLong);
  std::vector<int> shuffled;
  for (int64_t i = 0; i < order.size(0); ++i) shuffled.push_back(others[order[i].item<int64_t>()]);
  // The first of the shuffled views, then from the first half of them (at least `count`) each time
  // the one farthest from those already taken.
  const std::vector<int> pool(shuffled.begin(), shuffled.begin() + std::max<int>(count, (shuffled.size() + 1) / 2));
  std::vector<int> sources{pool.front()};
  while (static_cast<int>(sources.size()) < count) {
    int best = -1;
    double best_distance = -1;
    for (int c : pool) {
      if (std::find(sources.begin(), sources.end(), c) != sources.end()) continue;
      double distance = std::numeric_limits<double>::infinity();
      for (int s : sources) distance = std::min(distance, ViewDistance(scene, s, c, Nearness::kBySceneKind));
      if (distance > best_distance) best = c, best_distance = distance;
    }
    sources.push_back(best);
  }
  return sources;
}

PixelSample SamplePixels(const TrainingView& view, const torch::Tensor& pick) {
  const torch::Tensor image = ViewImage(view);
  const int64_t width = image.size(2);
  const torch::Tensor rows = torch::div(pick, width, "floor"), columns = pick - rows * width;
  PixelSample s;
  s.pixels = torch::stack({columns, rows}, 1).to(torch::kFloat32) + 0.5;
  s.colours = ToFloatImage(image.flatten(1).index_select(1, pick).t());
  return s;
}

SourceViews StackSources(const TrainingScene& scene, const std::vector<int>& indices, const torch::Tensor& features) {
  std::vector<torch::Tensor> images, ks, rs, ts;
  for (int i : indices) {
    const TrainingView& v = scene.views[i];
    images.push_back(ToFloatImage(ViewImage(v)));
    ks.push_back(v.tensors.intrinsics);
    rs.push_back(v.tensors.rotation);
    ts.push_back(v.tensors.translation);
  }
  SourceViews s;
  s.images = torch::stack(images);
  s.features = features;
  s.intrinsics = torch::stack(ks);
  s.rotation = torch::stack(rs);
  s.translation = torch::stack(ts);
  s.centres = -torch::matmul(s.rotation.transpose(1, 2), s.translation.unsqueeze(-1)).squeeze(-1);
  return s;
}

SourceViews EncodeSources(Network& network, const TrainingScene& scene, const std::vector<int>& indices, double feature_scale) {
  SourceViews s = StackSources(scene, indices, {});
  s.features = network->feature_net(ResizeForEncoder(s.images, feature_scale));
  return s;
}

torch::Tensor ResizeForEncoder(const torch::Tensor& images, double scale) {
  if (scale == 1) return images;
  const int64_t h = std::max<int64_t>(16, std::lround(images.size(2) * scale));
  const int64_t w = std::max<int64_t>(16, std::lround(images.size(3) * scale));
  auto resize = torch::nn::functional::InterpolateFuncOptions().size(std::vector<int64_t>{h, w});
  if (scale < 1) resize.mode(torch::kArea);  // bilinear would alias; area would only repeat pixels when enlarging
  else resize.mode(torch::kBilinear).align_corners(false);
  return torch::nn::functional::interpolate(images, resize);
}

}  // namespace sparsenvs
