#include "pipeline/render/view_renderer.h"

#include <ATen/Parallel.h>

#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "pipeline/common/metrics.h"
#include "pipeline/render/render_image.h"

namespace sparsenvs {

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
                      const ViewConfig& config, FeatureCache* cache, Profile* profile) {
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
                        const ViewConfig& config, FeatureCache* cache, Profile* profile) {
  ViewResult result = RenderView(network, scene, target, sources, config, cache, profile);
  result.truth = TensorToImage(ToFloatImage(ViewImage(scene.views[target])));
  result.psnr = Psnr(result.rgb, result.truth);
  result.ssim = Ssim(result.rgb, result.truth);
  return result;
}

}  // namespace sparsenvs
