#pragma once
// Coarse-to-fine rendering of ray batches with the network (docs/design.md §4).
#include <torch/torch.h>

#include <array>
#include <optional>
#include <utility>

#include "model/network.h"
#include "model/volume_rendering.h"

namespace sparsenvs {

struct RayBatch {
  torch::Tensor origins;     // [R,3]
  torch::Tensor directions;  // [R,3]; sample depth z means the point origin + z * direction
  torch::Tensor near, far;   // [R]
  // Optional per-ray uniforms in [0,1) for the jittered coarse depths [R,coarse] and the fine pass's
  // inverse-transform draws [R,fine]; where defined they replace draws from the generator, so that
  // a batch split into shards (distributed training) samples exactly as the whole batch would.
  torch::Tensor coarse_uniforms, fine_uniforms;
  // Optional [R]: the depth interval that holds the visible surface (from a cheaper pass, see
  // RenderOptions::surface_samples); where defined the ray is sampled only inside it.
  torch::Tensor surface_near, surface_far;
  // Optional [R,surface_samples + surface_context]: the surface pass's jitter (as coarse_uniforms):
  // first the samples inside the interval, then the context samples.
  torch::Tensor surface_uniforms;
};

// The batch with f applied to each of its defined per-ray tensors (undefined ones stay so): one
// place that names every field, for taking a subset or a slice of the rays.
template <typename F>
RayBatch MapRays(const RayBatch& rays, F f) {
  auto g = [&](const torch::Tensor& x) { return x.defined() ? f(x) : x; };
  return {g(rays.origins),         g(rays.directions),    g(rays.near),         g(rays.far),
          g(rays.coarse_uniforms), g(rays.fine_uniforms), g(rays.surface_near), g(rays.surface_far),
          g(rays.surface_uniforms)};
}

struct RenderOptions {
  int coarse_samples = 48;
  int fine_samples = 48;
  bool inverse_depth = true;                  // forward-facing scenes; false for 360 degree scenes
  c10::optional<at::Generator> generator;     // jittered samples (training); none: deterministic
  // Exact savings (the same result up to float rounding):
  bool skip_unseen = true;   // fuse only samples some source view sees (the others have no density)
  bool reuse_coarse = true;  // the fine pass reuses the coarse samples' fused tokens and colours
  // Approximations, off at 0:
  double empty_ray_opacity = 0;  // a ray whose coarse opacity is below this keeps its coarse result (no fine pass)
  double termination = 0;        // the fine pass leaves out samples past the point where the coarse
                                 // transmittance falls below this (early ray termination)
  // Sampling where the surface is: for rays with a surface interval (RayBatch::surface_near/_far),
  // this many samples evenly inside it, fused and composited in one pass (no coarse pass); 0: off.
  // With `generator` (training) each sample is jittered inside its bin, else at the bin's middle.
  int surface_samples = 0;
  int surface_context = 0;  // and this many more over the whole [near, far] (coarse-like), sorted in with them
  // > 0: RenderOutput::interval_near/_far get each ray's depth interval holding all but this share
  // of its weight (half of it below, half above).
  double interval_mass = 0;
  // Training the surface pass beside the coarse-to-fine one (`train --surface-joint`): > 0, with
  // surface_samples > 0, a ray without a surface interval gets its own from its fine weights (all but
  // this share of them, no gradient, widened by joint_margin as WidenedInterval does; a ray under
  // joint_empty_opacity its whole [near, far]), and RenderOutput::surface the surface pass inside it.
  double joint_mass = 0;
  double joint_margin = 0.1;
  double joint_empty_opacity = 0.05;
  // The network's matrix products in bf16 (model/precision.h; inference only, where the CPU has
  // AVX-512 BF16, else float); compositing stays in float.
  bool bf16 = false;
  // The view fusion, colour head and density in fused CPU kernels (model/fused_kernels.h) where
  // they apply (float, the part's weights and inputs recording no gradient): the same result to
  // float rounding. false: LibTorch's operations throughout.
  bool fused_kernels = true;
  // [3]: the colour a ray's remaining transmittance takes (rgb + (1 - opacity) * background), as
  // NeRF renders its white-background synthetic scenes; undefined: black (nothing added).
  torch::Tensor background;
  // [3]: the colour of what is left transparent on a ray none of whose coarse samples any source
  // sees, where `background` is undefined. Weights trained to leave transparency black were never
  // shown such a ray with a background to match, and nothing on it is evaluated; undefined: black.
  torch::Tensor unseen_background;
};

// The background a network renders a scene over: the scene's, where the weights were trained to
// composite one (NetworkConfig::composite_background), else undefined (black).
torch::Tensor RenderBackground(const NetworkConfig& config, const std::optional<std::array<float, 3>>& scene_background);
// The colour of the rays no source sees (RenderOptions::unseen_background): the scene's background
// where the weights do not composite one, else undefined (RenderBackground covers every ray).
torch::Tensor UnseenRayBackground(const NetworkConfig& config, const std::optional<std::array<float, 3>>& scene_background);
// Sets both of them in *options: what a command that renders (not one that trains) uses.
void SetRenderBackgrounds(const NetworkConfig& config, const std::optional<std::array<float, 3>>& scene_background, RenderOptions* options);

struct RenderOutput {
  CompositeOutput coarse;
  // Samples the network fused per ray (coarse + fine, after the savings above), averaged.
  double samples_per_ray = 0;
  CompositeOutput fine;  // undefined tensors when fine_samples == 0
  torch::Tensor interval_near, interval_far;  // [R], with RenderOptions::interval_mass
  CompositeOutput surface;                    // with RenderOptions::joint_mass, else undefined tensors
  // The result to show: fine when there is a fine pass, else coarse.
  const CompositeOutput& best() const { return fine.rgb.defined() ? fine : coarse; }
};

// The fine pass evaluates the coarse and the importance samples together, sorted by depth. For a ray
// left out of the fine pass (empty_ray_opacity) `fine` holds its coarse colour, depth and opacity and
// zero weights.
RenderOutput RenderRays(Network& network, const SourceViews& sources, const RayBatch& rays, const RenderOptions& options);
// A surface interval [lo, hi] widened by `margin` of its width (+ margin x 1 % of far - near) on each
// side, inside [near, far] (numbers for one range, or a tensor per ray): how RenderImage widens the
// intervals of its low-resolution grid and SetOwnSurfaceIntervals a ray's own.
template <typename Bound>
std::pair<torch::Tensor, torch::Tensor> WidenedInterval(const torch::Tensor& lo, const torch::Tensor& hi, const Bound& near, const Bound& far,
                                                        double margin) {
  const torch::Tensor pad = margin * (hi - lo) + margin * 0.01 * (far - near);
  return {(lo - pad).clamp(near, far), (hi + pad).clamp(near, far)};
}

// Gives each ray of *rays its surface interval from its own render with `options`' coarse and fine
// samples (no gradient): the depth range holding all but `mass` of its weight, widened by `margin`
// (WidenedInterval); a ray whose opacity is below `empty_opacity` gets its whole
// [near, far]. What `train --surface-samples` trains the surface pass on.
void SetOwnSurfaceIntervals(Network& network, const SourceViews& sources, RayBatch* rays, RenderOptions options, double mass, double margin,
                            double empty_opacity);

// eq. (10): MSE of the coarse plus MSE of the fine colours against target [R,3], plus the surface
// pass's MSE where it was rendered beside them (RenderOptions::joint_mass).
torch::Tensor RenderLoss(const RenderOutput& output, const torch::Tensor& target);

}  // namespace sparsenvs
