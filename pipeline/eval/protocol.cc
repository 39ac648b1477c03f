#include "pipeline/eval/protocol.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "io/check.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "pipeline/common/metrics.h"
#include "pipeline/render/render_image.h"

namespace sparsenvs {
namespace fs = std::filesystem;

std::string LocateWeights(const std::string& path) {
  fs::path p(path);
  if (!fs::exists(p) && path == kDefaultCheckpoint) {
    std::error_code error;
    const fs::path self = fs::read_symlink("/proc/self/exe", error);
    const fs::path installed = self.parent_path().parent_path() / kInstalledWeightsDir / p.filename();
    if (!error && fs::exists(installed)) p = installed;
    else if (fs::exists(fs::path(SPARSENVS_SOURCE_DIR) / p)) p = fs::path(SPARSENVS_SOURCE_DIR) / p;
  }
  return fs::exists(p) ? fs::absolute(p).lexically_normal().string() : path;
}

ProtocolScene LoadProtocolScene(const std::string& dir, const std::string& protocol) {
  ProtocolScene p;
  p.llff = protocol == "llff";
  // LLFF's own scenes are scored on images_8/ as they are; an LLFF folder without it (one that
  // `prepare` wrote) on its images brought to the network's working size.
  const bool llff_release = fs::is_directory(fs::path(dir) / "images_8");
  const Scene scene = !p.llff ? LoadBlenderScene(dir, 400) : LoadLlffScene(dir, llff_release ? 8 : DetectLlffFactor(dir));
  p.data = MakeTrainingScene(scene, fs::path(dir).filename().string(), !p.llff ? 400 : llff_release ? 100000 : kProtocolMaxSize);
  for (size_t i = 0; i < p.data.views.size(); ++i) (p.data.views[i].split == "test" ? p.test : p.train).push_back(static_cast<int>(i));
  return p;
}

std::vector<int> SpreadIndices(int n, int count) {
  SNV_CHECK(count >= 1 && count <= n);
  std::vector<int> indices;
  // numpy's linspace: start + i * step, the last point exactly n - 1.
  const double step = count > 1 ? static_cast<double>(n - 1) / (count - 1) : 0;
  for (int i = 0; i < count; ++i) {
    const double x = i == count - 1 ? n - 1 : i * step;
    indices.push_back(static_cast<int>(std::nearbyint(x)));  // the default rounding mode: halves to even
  }
  return indices;
}

std::vector<int> ProtocolScene::FixedSources(int count) const {
  static const int kDietNerfFrames[] = {26, 86, 2, 55, 75, 93, 16, 73};
  if (test.empty()) throw Error(Msg() << data.name << ": no test view to render");
  std::vector<int> candidates;
  for (int i : train)
    if (llff || data.views[i].split == "train") candidates.push_back(i);
  const int n = static_cast<int>(candidates.size());
  if (count < 2) throw Error(Msg() << data.name << ": the sparse-input protocol takes 2 or more sources, not " << count);
  if (n < count)
    throw Error(Msg() << data.name << ": " << n << " candidate source view" << (n == 1 ? "" : "s") << ", the protocol takes " << count);
  std::vector<int> sources;
  const int dietnerf = static_cast<int>(std::size(kDietNerfFrames));
  if (!llff && count <= dietnerf && n > *std::max_element(kDietNerfFrames, kDietNerfFrames + count)) {
    for (int i = 0; i < count; ++i) sources.push_back(candidates[kDietNerfFrames[i]]);
  } else {
    for (int i : SpreadIndices(n, count)) sources.push_back(candidates[i]);
  }
  std::vector<int> sorted = sources;
  std::sort(sorted.begin(), sorted.end());
  if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end()) throw Error(Msg() << data.name << ": the protocol's sources coincide");
  return sources;
}

SourceProtocol ParseSourceProtocol(const std::string& name) {
  if (name != "nearest3" && name != "sparse3" && name != "sparse2")
    throw Error(Msg() << "unknown source protocol '" << name << "' (nearest3, sparse3 or sparse2)");
  return SourceProtocol{name};
}

torch::Tensor EncodeView(Network& network, const TrainingView& view, double feature_scale) {
  torch::NoGradGuard no_grad;
  return network->feature_net(ResizeForEncoder(ToFloatImage(ViewImage(view)).unsqueeze(0), feature_scale)).squeeze(0);
}

SourceViews FeatureCache::Sources(Network& network, const TrainingScene& scene, const std::vector<int>& views, double feature_scale,
                                  bool mirrored) {
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> features;
  for (int i : views) {
    torch::Tensor& cached = cache_[{i, feature_scale, mirrored}];
    if (!cached.defined()) cached = EncodeView(network, scene.views[i], feature_scale);
    features.push_back(cached);
  }
  return StackSources(scene, views, torch::stack(features));
}

ViewResult RenderView(Network& network, const TrainingScene& scene, int target, const std::vector<int>& sources,
                      const ProtocolConfig& config, FeatureCache* cache, Profile* profile) {
  if (config.threads > 0) at::set_num_threads(config.threads);
  const TrainingView& view = scene.views[target];
  ViewResult result;
  result.name = view.name;
  result.sources = sources;
  // Object scenes keep their own bounds although training widens every scene's (RayRange): over
  // the widened range lego's first five views score 0.27 dB lower (docs/experiments.md, "Object scenes' ray range").
  std::tie(result.near, result.far) =
      scene.kind == SceneKind::kForwardFacing ? RayRange(view) : std::pair<double, double>{view.near, view.far};

  const auto start = std::chrono::steady_clock::now();
  const int width = view.camera.width, height = view.camera.height;
  const int rw = std::max(1, static_cast<int>(std::lround(width * config.render_scale)));
  const int rh = std::max(1, static_cast<int>(std::lround(height * config.render_scale)));
  RenderOptions render = config.render;
  render.generator = c10::nullopt;
  SetRenderBackgrounds(network->config, scene.background, &render);
  // One render of `target` in `in` (the scene or its mirror); progress runs over both halves.
  auto render_in = [&](const TrainingScene& in, bool mirrored, double progress_from, double progress_share) {
    const SourceViews s = cache->Sources(network, in, sources, config.feature_scale, mirrored);
    const TrainingView& v = in.views[target];
    const CameraTensors camera = rw == width && rh == height ? v.tensors : ToTensors(v.camera.Scaled(rw, rh), v.cam_from_world);
    std::function<void(double)> progress;
    if (config.progress) progress = [&](double f) { config.progress(progress_from + progress_share * f); };
    return RenderImage(network, s, camera, rw, rh, result.near, result.far, render, config.chunk_rays, progress, config.guide);
  };
  network->profile = profile;
  RenderedImage image = render_in(scene, false, 0, config.mirror_average ? 0.5 : 1);
  if (config.mirror_average) {
    // The views used, reflected; the others stay as they are (unused). Bounds are unchanged by a
    // reflection, so the same near/far apply.
    TrainingScene mirror = scene;
    for (int i : sources) mirror.views[i] = MirroredView(scene.views[i]);
    mirror.views[target] = MirroredView(scene.views[target]);
    AverageWithMirrored(&image, render_in(mirror, true, 0.5, 0.5));
  }
  network->profile = nullptr;
  result.rgb = image.rgb;
  result.depth = image.depth;
  result.opacity = image.opacity;
  if (rw != width || rh != height) {
    cv::resize(image.rgb, result.rgb, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
    cv::resize(image.depth, result.depth, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
    cv::resize(image.opacity, result.opacity, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  result.samples_per_ray = image.samples_per_ray;
  return result;
}

ViewResult RenderTarget(Network& network, const TrainingScene& scene, int target, const std::vector<int>& sources,
                        const ProtocolConfig& config, FeatureCache* cache, Profile* profile) {
  ViewResult result = RenderView(network, scene, target, sources, config, cache, profile);
  result.truth = TensorToImage(ToFloatImage(ViewImage(scene.views[target])));
  result.psnr = Psnr(result.rgb, result.truth);
  result.ssim = Ssim(result.rgb, result.truth);
  return result;
}

}  // namespace sparsenvs
