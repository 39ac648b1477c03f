#include "pipeline/training_data.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "io/check.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"

namespace sparsenvs {
namespace fs = std::filesystem;

Scene ReadAnyScene(const fs::path& dir) {
  if (fs::exists(dir / "poses_bounds.npy")) return LoadLlffScene(dir, DetectLlffFactor(dir));
  if (fs::exists(dir / "transforms_train.json")) return LoadBlenderScene(dir, 400);
  if (fs::exists(dir / "transforms.json")) return LoadTransformsScene(dir / "transforms.json");
  throw Error(Msg() << dir.string() << ": not a scene folder (no poses_bounds.npy, transforms_train.json or transforms.json)");
}

TrainingScene MakeTrainingScene(const Scene& scene, const std::string& name, int max_size) {
  TrainingScene out;
  out.name = name;
  out.kind = scene.kind;
  for (const SceneView& v : scene.views) {
    cv::Mat rgb = LoadImageRgb(v.source_image);
    // source_camera describes the stored images at their reference size; scale it to the file's.
    Camera camera = v.source_camera.Scaled(rgb.cols, rgb.rows);
    if (camera.has_distortion()) {
      cv::Mat k, undistorted;
      cv::eigen2cv(camera.K(), k);
      cv::undistort(rgb, undistorted, k, std::vector<double>(camera.distortion.begin(), camera.distortion.end()), k);
      rgb = undistorted;
      camera.distortion = {0, 0, 0, 0};
    }
    const double scale = std::min(1.0, static_cast<double>(max_size) / std::max(rgb.cols, rgb.rows));
    const int width = static_cast<int>(std::lround(rgb.cols * scale)), height = static_cast<int>(std::lround(rgb.rows * scale));
    rgb = ResizeArea(rgb, width, height);
    camera = camera.Scaled(width, height);
    TrainingView view;
    view.name = v.name;
    view.split = v.split;
    view.image = ImageToUint8(rgb);
    view.camera = camera;
    view.cam_from_world = v.cam_from_world;
    view.tensors = ToTensors(camera, v.cam_from_world);
    view.near = v.near;
    view.far = v.far;
    if (!out.views.empty() && (view.image.size(1) != out.views.front().image.size(1) || view.image.size(2) != out.views.front().image.size(2)))
      throw Error(Msg() << v.source_image.string() << ": image size differs from the scene's first image; sparsenvs needs one size per scene");
    out.views.push_back(std::move(view));
  }
  return out;
}

TrainingScene LoadTrainingScene(const fs::path& dir, int max_size) {
  return MakeTrainingScene(ReadAnyScene(dir), dir.filename().string(), max_size);
}

std::pair<double, double> RayRange(const TrainingView& view) { return {0.9 * view.near, 1.1 * view.far}; }

std::vector<int> NearestViews(const TrainingScene& scene, int target, const std::vector<int>& candidates, int count) {
  const Rigid3& t = scene.views[target].cam_from_world;
  std::vector<std::pair<double, int>> scored;
  for (int c : candidates) {
    if (c == target) continue;
    const Rigid3& p = scene.views[c].cam_from_world;
    const double score = scene.kind == SceneKind::kForwardFacing ? (p.centre - t.centre).norm()
                                                                 : std::acos(std::clamp(p.ViewDirection().dot(t.ViewDirection()), -1.0, 1.0));
    scored.emplace_back(score, c);
  }
  std::sort(scored.begin(), scored.end());
  std::vector<int> out;
  for (int i = 0; i < std::min<int>(count, scored.size()); ++i) out.push_back(scored[i].second);
  return out;
}

PixelSample SamplePixels(const TrainingView& view, const torch::Tensor& pick) {
  const int64_t width = view.image.size(2);
  const torch::Tensor rows = torch::div(pick, width, "floor"), columns = pick - rows * width;
  PixelSample s;
  s.pixels = torch::stack({columns, rows}, 1).to(torch::kFloat32) + 0.5;
  s.colours = ToFloatImage(view.image.flatten(1).index_select(1, pick).t());
  return s;
}

SourceViews StackSources(const TrainingScene& scene, const std::vector<int>& indices, const torch::Tensor& features) {
  std::vector<torch::Tensor> images, ks, rs, ts;
  for (int i : indices) {
    const TrainingView& v = scene.views[i];
    images.push_back(ToFloatImage(v.image));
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

SourceViews EncodeSources(Network& network, const TrainingScene& scene, const std::vector<int>& indices) {
  SourceViews s = StackSources(scene, indices, {});
  s.features = network->feature_net(s.images);
  return s;
}

}  // namespace sparsenvs
