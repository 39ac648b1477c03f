#include "pipeline/protocol.h"

#include <ATen/Parallel.h>

#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "io/check.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "pipeline/metrics.h"
#include "pipeline/render_image.h"

namespace sparsenvs {

ProtocolScene LoadProtocolScene(const std::string& dir, const std::string& protocol) {
  ProtocolScene p;
  p.llff = protocol == "llff";
  const Scene scene = p.llff ? LoadLlffScene(dir, 8) : LoadBlenderScene(dir, 400);
  p.data = MakeTrainingScene(scene, std::filesystem::path(dir).filename().string(), p.llff ? 100000 : 400);
  for (size_t i = 0; i < p.data.views.size(); ++i) (p.data.views[i].split == "test" ? p.test : p.train).push_back(static_cast<int>(i));
  return p;
}

SourceViews FeatureCache::Sources(Network& network, const TrainingScene& scene, const std::vector<int>& views, double feature_scale) {
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> features;
  for (int i : views) {
    torch::Tensor& cached = cache_[{i, feature_scale}];
    if (!cached.defined()) {
      torch::Tensor input = ToFloatImage(ViewImage(scene.views[i])).unsqueeze(0);
      if (feature_scale != 1) {
        const int64_t h = std::max<int64_t>(16, std::lround(input.size(2) * feature_scale));
        const int64_t w = std::max<int64_t>(16, std::lround(input.size(3) * feature_scale));
        input = torch::nn::functional::interpolate(
            input, torch::nn::functional::InterpolateFuncOptions().size(std::vector<int64_t>{h, w}).mode(torch::kArea));
      }
      cached = network->feature_net(input).squeeze(0);
    }
    features.push_back(cached);
  }
  return StackSources(scene, views, torch::stack(features));
}

ViewResult RenderTarget(Network& network, const TrainingScene& scene, int target, const std::vector<int>& sources,
                        const ProtocolConfig& config, FeatureCache* cache, Profile* profile) {
  if (config.threads > 0) at::set_num_threads(config.threads);
  const TrainingView& view = scene.views[target];
  ViewResult result;
  result.name = view.name;
  result.sources = sources;
  std::tie(result.near, result.far) =
      scene.kind == SceneKind::kForwardFacing ? RayRange(view) : std::pair<double, double>{view.near, view.far};

  const auto start = std::chrono::steady_clock::now();
  const SourceViews s = cache->Sources(network, scene, sources, config.feature_scale);
  const int width = scene.width(), height = scene.height();
  const int rw = std::max(1, static_cast<int>(std::lround(width * config.render_scale)));
  const int rh = std::max(1, static_cast<int>(std::lround(height * config.render_scale)));
  const CameraTensors camera = rw == width && rh == height ? view.tensors : ToTensors(view.camera.Scaled(rw, rh), view.cam_from_world);
  network->profile = profile;
  RenderOptions render = config.render;
  render.generator = c10::nullopt;
  const RenderedImage image = RenderImage(network, s, camera, rw, rh, result.near, result.far, render, config.chunk_rays, config.progress);
  network->profile = nullptr;
  result.rgb = image.rgb;
  result.depth = image.depth;
  if (rw != width || rh != height) {
    cv::resize(image.rgb, result.rgb, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
    cv::resize(image.depth, result.depth, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  result.samples_per_ray = image.samples_per_ray;
  result.truth = TensorToImage(ToFloatImage(ViewImage(view)));
  result.psnr = Psnr(result.rgb, result.truth);
  result.ssim = Ssim(result.rgb, result.truth);
  return result;
}

}  // namespace sparsenvs
