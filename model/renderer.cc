#include "model/renderer.h"

#include "model/fused_kernels.h"
#include "model/precision.h"
#include "model/sampling.h"

#include <limits>

namespace sparsenvs {
namespace {

// Per-sample records of R rays with N samples each.
struct RaySamples {
  torch::Tensor fused;  // [R,N,D]
  torch::Tensor rgb;    // [R,N,3]
  torch::Tensor count;  // [R,N]
};

// Fuses the samples at depths z [R,N]; active [R,N] bool or undefined (all). Adds the number of
// samples the network evaluates to *evaluated.
RaySamples Fuse(Network& network, const SourceViews& sources, const RayBatch& rays, const torch::Tensor& z, bool skip_unseen,
                const torch::Tensor& active, double* evaluated) {
  const int64_t r = z.size(0), n = z.size(1);
  const torch::Tensor points = rays.origins.unsqueeze(1) + z.unsqueeze(-1) * rays.directions.unsqueeze(1);  // [R,N,3]
  const SampleFeatures f = network->FuseSamples(sources, points.reshape({r * n, 3}), rays.directions.repeat_interleave(n, 0), skip_unseen,
                                                active.defined() ? active.reshape({r * n}) : active);
  *evaluated += skip_unseen ? static_cast<double>((f.count > 0).sum().item<int64_t>()) : static_cast<double>(r * n);
  return {f.fused.view({r, n, -1}), f.rgb.view({r, n, 3}), f.count.view({r, n})};
}

// The samples' positions on their rays where the network reads them, else undefined.
torch::Tensor Positions(Network& network, const RayBatch& rays, const torch::Tensor& z, const RenderOptions& options) {
  if (network->config.ray_position_frequencies == 0) return {};
  return SamplePositions(z.detach(), rays.near, rays.far, options.inverse_depth);
}

RayBatch SelectRays(const RayBatch& rays, const torch::Tensor& index) {
  return MapRays(rays, [&](const torch::Tensor& x) { return x.index_select(0, index); });
}

// The network's bf16 outputs (RenderOptions::bf16) in float; float and double as they are.
torch::Tensor Widened(const torch::Tensor& x) { return x.scalar_type() == torch::kBFloat16 ? x.to(torch::kFloat) : x; }

// Compositing in float or double whatever precision the network's products had.
CompositeOutput CompositeInFloat(const torch::Tensor& sigma, const torch::Tensor& rgb, const torch::Tensor& z) {
  return Composite(Widened(sigma), Widened(rgb), z);
}

// Gathers along dim 1 of x [R,N,...] by index [R,N].
torch::Tensor GatherSamples(const torch::Tensor& x, const torch::Tensor& index) {
  if (x.dim() == 2) return x.gather(1, index);
  return x.gather(1, index.unsqueeze(-1).expand({index.size(0), index.size(1), x.size(2)}));
}

// The fine pass for rays with coarse depths z_coarse, coarse samples `coarse` and coarse weights.
CompositeOutput FinePass(Network& network, const SourceViews& sources, const RayBatch& rays, const torch::Tensor& z_coarse,
                         const RaySamples& coarse, const torch::Tensor& coarse_weights, const torch::Tensor& coarse_sigma,
                         const RenderOptions& options, double* samples, torch::Tensor* depths) {
  const int64_t n = z_coarse.size(1);
  // Each coarse sample owns the interval between the midpoints to its neighbours.
  const torch::Tensor mids = 0.5 * (z_coarse.narrow(1, 1, n - 1) + z_coarse.narrow(1, 0, n - 1));
  const torch::Tensor bins = torch::cat({z_coarse.narrow(1, 0, 1), mids, z_coarse.narrow(1, n - 1, 1)}, 1);
  const torch::Tensor z_fine = SamplePdf(bins, coarse_weights.detach(), options.fine_samples, options.generator, rays.fine_uniforms).detach();
  const auto [z_all, order] = torch::sort(torch::cat({z_coarse, z_fine}, 1), 1);

  // Early termination: the first coarse sample after which the coarse transmittance is below the
  // threshold ends the ray; samples beyond its bin are left out (as if no view saw them).
  torch::Tensor active_fine, active_all;
  if (options.termination > 0) {
    const torch::Tensor below = torch::exp(-torch::cumsum(coarse_sigma.detach(), 1)) < options.termination;  // [R,N]
    const torch::Tensor first = std::get<1>(below.to(torch::kInt).max(1));
    const torch::Tensor stop = torch::where(below.any(1), bins.gather(1, (first + 1).unsqueeze(1)).squeeze(1),
                                            torch::full_like(rays.far, std::numeric_limits<double>::infinity()));
    active_fine = z_fine <= stop.unsqueeze(1);
    active_all = z_all <= stop.unsqueeze(1);
  }
  RaySamples all;
  if (options.reuse_coarse) {
    const RaySamples fine = Fuse(network, sources, rays, z_fine, options.skip_unseen, active_fine, samples);
    all.fused = GatherSamples(torch::cat({coarse.fused, fine.fused}, 1), order);
    all.rgb = GatherSamples(torch::cat({coarse.rgb, fine.rgb}, 1), order);
    all.count = GatherSamples(torch::cat({coarse.count, fine.count}, 1), order);
    if (active_all.defined()) all.count = all.count * active_all.to(all.count.dtype());
  } else {
    all = Fuse(network, sources, rays, z_all, options.skip_unseen, active_all, samples);
  }
  const torch::Tensor sigma = network->Density(all.fused, all.count, Positions(network, rays, z_all, options));
  *depths = z_all;
  return CompositeInFloat(sigma, all.rgb, z_all);
}

// The depths below which `share` / 2 and above which `share` / 2 of each ray's weight lies, from
// weights [R,N] at sorted depths z [R,N]; a ray without weight gets its whole sampled range.
std::pair<torch::Tensor, torch::Tensor> WeightInterval(const torch::Tensor& weights, const torch::Tensor& z, double share) {
  const torch::Tensor w = weights.detach();
  const torch::Tensor total = w.sum(1, true);
  const torch::Tensor cdf = torch::cumsum(w, 1) / total.clamp_min(1e-12);
  const int64_t n = z.size(1);
  auto first_at = [&](double level) {
    const torch::Tensor index = (cdf < level).sum(1, true).clamp_max(n - 1);
    return z.gather(1, index).squeeze(1);
  };
  const torch::Tensor empty = total.squeeze(1) <= 1e-12;
  return {torch::where(empty, z.select(1, 0), first_at(0.5 * share)), torch::where(empty, z.select(1, n - 1), first_at(1 - 0.5 * share))};
}

// Sets each ray's surface interval from what it rendered: out's interval (RenderOptions::
// interval_mass) widened by `margin`, or its whole [near, far] where its opacity is below
// `empty_opacity`; no gradient flows through it.
void SetIntervalsFrom(const RenderOutput& out, double margin, double empty_opacity, RayBatch* rays) {
  const auto [lo, hi] = WidenedInterval(out.interval_near.detach(), out.interval_far.detach(), rays->near, rays->far, margin);
  const torch::Tensor empty = out.best().opacity.detach() < empty_opacity;
  rays->surface_near = torch::where(empty, rays->near, lo);
  rays->surface_far = torch::where(empty, rays->far, hi);
}

// Sampling where the surface is: surface_samples samples inside each ray's surface interval.
RenderOutput SurfacePass(Network& network, const SourceViews& sources, const RayBatch& rays, const RenderOptions& options, RaySamples* fused,
                         double* samples) {
  // Evenly in depth, at the bins' middles: inside a surface interval, spacing in inverse depth (as the
  // coarse samples of a forward-facing scene) crowds the near end and scored lower (fern: 21.27 dB
  // against 21.40 for its first test view, docs/benchmarks.md).
  const int64_t k = options.surface_samples, c = options.surface_context;
  const torch::Tensor& u = rays.surface_uniforms;
  TORCH_CHECK(!u.defined() || u.size(1) == k + c, "SurfacePass: surface_uniforms need ", k + c, " columns");
  torch::Tensor z = StratifiedDepths(rays.surface_near, rays.surface_far, k, false, options.generator, u.defined() ? u.narrow(1, 0, k) : u);
  if (c > 0)
    z = std::get<0>(torch::sort(
        torch::cat({StratifiedDepths(rays.near, rays.far, c, options.inverse_depth, options.generator, u.defined() ? u.narrow(1, k, c) : u), z},
                   1),
        1));
  *fused = Fuse(network, sources, rays, z, options.skip_unseen, {}, samples);
  const torch::Tensor sigma = network->Density(fused->fused, fused->count, Positions(network, rays, z, options));
  RenderOutput out;
  out.coarse = CompositeInFloat(sigma, fused->rgb, z);
  if (options.interval_mass > 0) std::tie(out.interval_near, out.interval_far) = WeightInterval(out.coarse.weights, z, options.interval_mass);
  return out;
}

// The coarse pass over [near, far] and the fine pass by importance; *coarse gets the coarse samples.
RenderOutput CoarseFinePass(Network& network, const SourceViews& sources, const RayBatch& rays, const RenderOptions& options,
                            RaySamples* coarse_out, double* samples) {
  RenderOutput out;
  const int64_t r = rays.origins.size(0);
  const torch::Tensor z_coarse = StratifiedDepths(rays.near, rays.far, options.coarse_samples, options.inverse_depth, options.generator,
                                                    rays.coarse_uniforms);
  RaySamples& coarse = *coarse_out;
  coarse = Fuse(network, sources, rays, z_coarse, options.skip_unseen, {}, samples);
  const torch::Tensor coarse_sigma = Widened(network->Density(coarse.fused, coarse.count, Positions(network, rays, z_coarse, options)));
  out.coarse = CompositeInFloat(coarse_sigma, coarse.rgb, z_coarse);
  torch::Tensor z_fine;  // the fine pass's depths, where every ray had one
  if (options.fine_samples > 0) {
    torch::Tensor index;  // the rays that get a fine pass; undefined: all
    if (options.empty_ray_opacity > 0) {
      const torch::Tensor needed = out.coarse.opacity.detach() >= options.empty_ray_opacity;
      if (needed.sum().item<int64_t>() < r) index = needed.nonzero().squeeze(1);
    }
    if (!index.defined()) {
      out.fine = FinePass(network, sources, rays, z_coarse, coarse, out.coarse.weights, coarse_sigma, options, samples, &z_fine);
    } else {
      auto pick = [&](const torch::Tensor& x) { return x.index_select(0, index); };
      const RaySamples picked{pick(coarse.fused), pick(coarse.rgb), pick(coarse.count)};
      torch::Tensor part_depths;
      const CompositeOutput part = FinePass(network, sources, SelectRays(rays, index), pick(z_coarse), picked, pick(out.coarse.weights),
                                            pick(coarse_sigma), options, samples, &part_depths);
      out.fine.rgb = out.coarse.rgb.index_copy(0, index, part.rgb);
      out.fine.depth = out.coarse.depth.index_copy(0, index, part.depth);
      out.fine.opacity = out.coarse.opacity.index_copy(0, index, part.opacity);
      out.fine.weights = torch::zeros({r, part.weights.size(1)}, part.weights.options()).index_copy(0, index, part.weights);
      out.fine.z = out.fine.weights.index_copy(0, index, part.z);  // the rays left out: zero weight at depth 0
    }
  }
  if (options.interval_mass > 0) {
    // From the fine pass where every ray had one, else from the coarse weights.
    std::tie(out.interval_near, out.interval_far) = z_fine.defined() ? WeightInterval(out.fine.weights, z_fine, options.interval_mass)
                                                                     : WeightInterval(out.coarse.weights, z_coarse, options.interval_mass);
  }
  return out;
}

}  // namespace

RenderOutput RenderRays(Network& network, const SourceViews& sources, const RayBatch& rays, const RenderOptions& options) {
  const int64_t r = rays.origins.size(0);
  double samples = 0;
  RaySamples coarse;
  const Bf16Products bf16(options.bf16 && !torch::GradMode::is_enabled() && CpuHasBf16Products());
  const FusedKernelScope fused_kernels(options.fused_kernels);
  const bool surface = options.surface_samples > 0 && rays.surface_near.defined();
  const bool joint = options.surface_samples > 0 && !surface && options.joint_mass > 0;
  RenderOptions first = options;
  if (joint) first.interval_mass = options.joint_mass;
  RenderOutput out = surface ? SurfacePass(network, sources, rays, options, &coarse, &samples)
                             : CoarseFinePass(network, sources, rays, first, &coarse, &samples);
  if (joint) {
    RayBatch own = rays;
    SetIntervalsFrom(out, options.joint_margin, options.joint_empty_opacity, &own);
    RaySamples fused;
    out.surface = SurfacePass(network, sources, own, options, &fused, &samples).coarse;
  }
  // What a ray leaves transparent takes the background: on every ray, or (unseen_background) only
  // on the rays none of whose coarse samples any source sees.
  const bool every_ray = options.background.defined();
  const torch::Tensor& colour = every_ray ? options.background : options.unseen_background;
  if (colour.defined()) {
    const torch::Tensor background = colour.to(out.coarse.rgb.options()).view({1, 3});
    torch::Tensor unseen;
    if (!every_ray) unseen = (coarse.count.sum(1) == 0).unsqueeze(1).to(out.coarse.rgb.dtype());  // [R,1]
    for (CompositeOutput* c : {&out.coarse, &out.fine, &out.surface}) {
      if (!c->rgb.defined()) continue;
      torch::Tensor left = (1 - c->opacity).unsqueeze(1);
      if (!every_ray) left = unseen * left;
      c->rgb = c->rgb + left * background;
    }
  }
  out.samples_per_ray = r > 0 ? samples / static_cast<double>(r) : 0;
  return out;
}

namespace {
torch::Tensor Colour(const std::array<float, 3>& c) { return torch::tensor({c[0], c[1], c[2]}, torch::kFloat); }
}  // namespace

torch::Tensor RenderBackground(const NetworkConfig& config, const std::optional<std::array<float, 3>>& scene_background) {
  if (!config.composite_background || !scene_background) return {};
  return Colour(*scene_background);
}

torch::Tensor UnseenRayBackground(const NetworkConfig& config, const std::optional<std::array<float, 3>>& scene_background) {
  if (config.composite_background || !scene_background) return {};
  return Colour(*scene_background);
}

void SetRenderBackgrounds(const NetworkConfig& config, const std::optional<std::array<float, 3>>& scene_background, RenderOptions* options) {
  options->background = RenderBackground(config, scene_background);
  options->unseen_background = UnseenRayBackground(config, scene_background);
}

void SetOwnSurfaceIntervals(Network& network, const SourceViews& sources, RayBatch* rays, RenderOptions options, double mass, double margin,
                            double empty_opacity) {
  torch::NoGradGuard no_grad;
  options.surface_samples = 0;
  options.interval_mass = mass;
  RayBatch whole = *rays;
  whole.surface_near = whole.surface_far = torch::Tensor();
  SetIntervalsFrom(RenderRays(network, sources, whole, options), margin, empty_opacity, rays);
}

torch::Tensor RenderLoss(const RenderOutput& output, const torch::Tensor& target) {
  torch::Tensor loss = torch::mse_loss(output.coarse.rgb, target);
  if (output.fine.rgb.defined()) loss = loss + torch::mse_loss(output.fine.rgb, target);
  if (output.surface.rgb.defined()) loss = loss + torch::mse_loss(output.surface.rgb, target);
  return loss;
}

}  // namespace sparsenvs
