#include "pipeline/stages/finetune_data.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "model/renderer.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/render/tensor_bridge.h"

namespace sparsenvs {
namespace fs = std::filesystem;

cv::Rect HeldOutPatch(int k, int n, int width, int height, double side) {
  const int w = std::max(1, static_cast<int>(std::lround(side * width))), h = std::max(1, static_cast<int>(std::lround(side * height)));
  const double angle = 2 * M_PI * k / std::max(1, n);
  const double cx = width * (0.5 + 0.25 * std::cos(angle)), cy = height * (0.5 + 0.25 * std::sin(angle));
  const int x = std::clamp(static_cast<int>(std::lround(cx - w / 2.0)), 0, width - w);
  const int y = std::clamp(static_cast<int>(std::lround(cy - h / 2.0)), 0, height - h);
  return {x, y, w, h};
}

void HoldOutPatches(TrainingScene* scene, double side) {
  const int n = static_cast<int>(scene->views.size());
  for (int k = 0; k < n; ++k) {
    TrainingView& v = scene->views[k];
    const int width = v.camera.width, height = v.camera.height;
    const cv::Rect patch = HeldOutPatch(k, n, width, height, side);
    const torch::Tensor all = torch::arange(int64_t{width} * height, torch::kLong);
    const torch::Tensor x = all.remainder(width), y = torch::div(all, width, "floor");
    const torch::Tensor inside = (x >= patch.x) & (x < patch.x + patch.width) & (y >= patch.y) & (y < patch.y + patch.height);
    v.supervision.trainable = all.masked_select(inside.logical_not());
  }
}

SfmPoints AttachSfmPoints(const Workspace& ws, TrainingScene* scene) {
  SfmPoints out;
  const fs::path dir = ws.SparseDir();
  if (!fs::exists(dir / "points3D.bin") && !fs::exists(dir / "points3D.txt")) {
    out.fallback = "the workspace has no sfm model (an imported scene): no depth from points";
    return out;
  }
  const ColmapModel model = ReadColmapModel(dir);
  const Normalization normalization = ReadNormalization(ws);
  std::map<std::string, int> view_of_name;
  for (size_t i = 0; i < scene->views.size(); ++i) view_of_name[scene->views[i].name] = static_cast<int>(i);
  std::map<uint32_t, int> view_of_image;
  for (const auto& [id, image] : model.images)
    if (const auto it = view_of_name.find(image.name); it != view_of_name.end()) view_of_image[id] = it->second;
  std::vector<std::vector<char>> trainable(scene->views.size());  // per view and pixel; empty: every pixel
  for (size_t i = 0; i < scene->views.size(); ++i)
    if (const torch::Tensor& t = scene->views[i].supervision.trainable; t.defined()) {
      trainable[i].assign(static_cast<size_t>(scene->views[i].camera.width) * scene->views[i].camera.height, 0);
      const auto index = t.accessor<int64_t, 1>();
      for (int64_t j = 0; j < index.size(0); ++j) trainable[i][index[j]] = 1;
    }
  std::vector<std::vector<int64_t>> pixels(scene->views.size());
  std::vector<std::vector<float>> depths(scene->views.size()), weights(scene->views.size());
  for (const auto& [id, point] : model.points3d) {
    std::vector<int> seen_by;
    for (const ColmapTrackElement& e : point.track)
      if (const auto it = view_of_image.find(e.image_id); it != view_of_image.end() && std::find(seen_by.begin(), seen_by.end(), it->second) == seen_by.end())
        seen_by.push_back(it->second);
    if (seen_by.size() < 2) continue;
    const double confidence = std::min(1.0, (seen_by.size() - 1) / 2.0) / (1 + point.error * point.error);
    const Eigen::Vector3d x = (normalization.scene_from_photos * point.xyz.homogeneous()).head<3>();
    bool attached = false;
    for (int i : seen_by) {
      const TrainingView& v = scene->views[i];
      const Eigen::Vector3d c = v.cam_from_world * x;
      const auto [near, far] = RayRange(v);
      if (!(c.z() > near && c.z() < far)) continue;
      const double u = v.camera.fx * c.x() / c.z() + v.camera.cx, w = v.camera.fy * c.y() / c.z() + v.camera.cy;
      if (!(u >= 0 && u < v.camera.width && w >= 0 && w < v.camera.height)) continue;
      const int64_t pixel = static_cast<int64_t>(std::floor(w)) * v.camera.width + static_cast<int64_t>(std::floor(u));
      if (!trainable[i].empty() && !trainable[i][pixel]) continue;
      pixels[i].push_back(pixel);
      depths[i].push_back(static_cast<float>(c.z()));
      weights[i].push_back(static_cast<float>(confidence));
      attached = true;
      ++out.observations;
    }
    out.points += attached;
  }
  if (out.observations == 0) {
    out.fallback = Msg() << dir.string() << ": none of its " << model.points3d.size()
                         << " points is seen by two source views in front of them and inside their images: no depth from points";
    return out;
  }
  for (size_t i = 0; i < scene->views.size(); ++i) {
    ViewSupervision& s = scene->views[i].supervision;
    const int64_t n = static_cast<int64_t>(pixels[i].size());
    s.point_pixels = torch::from_blob(pixels[i].data(), {n}, torch::kLong).clone();
    s.point_depths = torch::from_blob(depths[i].data(), {n}, torch::kFloat32).clone();
    s.point_weights = torch::from_blob(weights[i].data(), {n}, torch::kFloat32).clone();
  }
  return out;
}

std::vector<int64_t> HeldOutPixels(int k, int n, int width, int height, double side) {
  const cv::Rect patch = HeldOutPatch(k, n, width, height, side);
  std::vector<int64_t> picks;
  for (int y = patch.y; y < patch.y + patch.height; y += 2)
    for (int x = patch.x; x < patch.x + patch.width; x += 2) picks.push_back(int64_t{y} * width + x);
  return picks;
}

std::vector<HeldOutScore> ScoreHeldOutPatches(const TrainingScene& scene, double side, Network& base, Network& tuned,
                                              double feature_scale) {
  torch::NoGradGuard no_grad;
  const int n = static_cast<int>(scene.views.size());
  std::vector<int> all(n);
  for (int i = 0; i < n; ++i) all[i] = i;
  std::vector<HeldOutScore> scores;
  double base_sum = 0, tuned_sum = 0;
  int64_t count = 0;
  for (int k = 0; k < n; ++k) {
    const TrainingView& view = scene.views[k];
    const std::vector<int64_t> picks = HeldOutPixels(k, n, view.camera.width, view.camera.height, side);
    const PixelSample sample = SamplePixels(view, torch::tensor(picks, torch::kLong));
    const std::vector<int> sources = NearestViews(scene, k, all, 3);
    const auto [near, far] = RayRange(view);
    const RayBatch rays = PixelRays(view.tensors, sample.pixels, near, far);
    double mse[2];
    Network* networks[2] = {&base, &tuned};
    for (int w = 0; w < 2; ++w) {
      Network& network = *networks[w];
      RenderOptions options;
      options.coarse_samples = network->config.coarse_samples;
      options.fine_samples = network->config.fine_samples;
      options.inverse_depth = scene.kind == SceneKind::kForwardFacing;
      SetRenderBackgrounds(network->config, scene.background, &options);
      const SourceViews s = EncodeSources(network, scene, sources, feature_scale);
      torch::Tensor rgb = RenderRays(network, s, rays, options).best().rgb;
      mse[w] = torch::mse_loss(rgb.clamp(0, 1), sample.colours).item<double>();
    }
    const int64_t m = static_cast<int64_t>(picks.size());
    scores.push_back({view.name, static_cast<int>(m), -10 * std::log10(mse[0]), -10 * std::log10(mse[1])});
    base_sum += mse[0] * m, tuned_sum += mse[1] * m, count += m;
  }
  scores.push_back({"all", static_cast<int>(count), -10 * std::log10(base_sum / count), -10 * std::log10(tuned_sum / count)});
  return scores;
}

void StartOverUnlessSettingsMatch(const std::filesystem::path& dir, const std::filesystem::path& settings_path,
                                  const nlohmann::json& settings, const char* message) {
  if (std::filesystem::exists(settings_path) && nlohmann::json::parse(ReadFile(settings_path), nullptr, false) != settings) {
    std::printf("finetune: %s\n", message);
    std::filesystem::remove_all(dir);
  }
  std::filesystem::create_directories(dir);
  WriteFileAtomic(settings_path, settings.dump(2) + "\n");
}

}  // namespace sparsenvs
