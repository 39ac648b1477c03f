#include "pipeline/train/step_on_threads.h"

#include <ATen/Parallel.h>
#include <torch/csrc/autograd/autograd.h>

#include <algorithm>

namespace sparsenvs {
namespace {

// The sum over threads, in thread order, of gradient i of per-thread lists [thread][input];
// undefined where no thread has one.
torch::Tensor SumOverThreads(const std::vector<std::vector<torch::Tensor>>& grads, size_t i) {
  torch::Tensor sum;
  for (const auto& g : grads)
    if (g[i].defined()) sum = sum.defined() ? sum + g[i] : g[i];
  return sum;
}

}  // namespace

StepOutput StepOnThreads(Network& network, SourceViews s, const RayBatch& rays, const RayLoss& ray_loss, const RenderOptions& render,
                         const std::vector<torch::Tensor>& per_ray, int threads) {
  TORCH_CHECK(rays.coarse_uniforms.defined(), "StepOnThreads: the rays' jitter must be drawn beforehand");
  const int64_t r = rays.origins.size(0);
  const torch::Tensor maps = s.features;
  const bool encode = maps.requires_grad();
  if (encode) s.features = maps.detach().requires_grad_(true);  // the rays' graphs end here
  std::vector<torch::Tensor> inputs = per_ray;
  if (encode) inputs.push_back(s.features);
  const int parts = static_cast<int>(std::min<int64_t>(threads, r));
  std::vector<std::vector<torch::Tensor>> grads(parts);
  std::vector<torch::Tensor> losses(parts), rgbs(parts);
  RenderOptions options = render;
  options.generator = c10::nullopt;
  at::parallel_for(0, parts, 1, [&](int64_t begin, int64_t end) {
    torch::AutoGradMode grad(true);
    for (int64_t k = begin; k < end; ++k) {
      const int64_t from = r * k / parts, to = r * (k + 1) / parts;
      const RayBatch share = MapRays(rays, [&](const torch::Tensor& x) { return x.slice(0, from, to); });
      const RenderOutput out = RenderRays(network, s, share, options);
      const torch::Tensor loss = ray_loss(out, from, to) * (static_cast<double>(to - from) / r);
      grads[k] = torch::autograd::grad({loss}, inputs, {}, false, false, /*allow_unused=*/true);
      losses[k] = loss.detach();
      rgbs[k] = out.best().rgb.detach();
    }
  });
  for (size_t i = 0; i < per_ray.size(); ++i)
    if (torch::Tensor sum = SumOverThreads(grads, i); sum.defined()) {
      torch::Tensor& grad = const_cast<torch::Tensor&>(per_ray[i]).mutable_grad();
      grad = grad.defined() ? grad + sum : sum;
    }
  if (encode)
    if (const torch::Tensor maps_grad = SumOverThreads(grads, per_ray.size()); maps_grad.defined())
      torch::autograd::backward({maps}, {maps_grad});
  StepOutput result{losses[0], torch::cat(rgbs)};
  for (int k = 1; k < parts; ++k) result.loss = result.loss + losses[k];
  return result;
}

StepOutput StepOnThreads(Network& network, SourceViews s, const RayBatch& rays, const torch::Tensor& colours, const RenderOptions& render,
                         const std::vector<torch::Tensor>& per_ray, int threads) {
  const RayLoss loss = [&](const RenderOutput& out, int64_t from, int64_t to) { return RenderLoss(out, colours.slice(0, from, to)); };
  return StepOnThreads(network, std::move(s), rays, loss, render, per_ray, threads);
}

}  // namespace sparsenvs
