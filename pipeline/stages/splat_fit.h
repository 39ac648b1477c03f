#pragma once
// Fitting 3D Gaussians (model/splats.h) to a scene's views: Adam on every parameter, a loss of L1 and
// D-SSIM against each view's image (its held-out pixels masked), densification by cloning and
// splitting where the screen-space gradient is large, pruning of transparent Gaussians. Deterministic
// from the seed and the step, so that a fit resumed from a checkpoint is the fit that was not stopped.
#include <functional>
#include <string>
#include <vector>

#include "model/splats.h"
#include "pipeline/render/checkpoint.h"

namespace sparsenvs {

// One image the Gaussians are fitted to: a photo, or the network's render of a view between and
// around them (a pseudo-view, the regulariser for what the photos do not constrain).
struct FitView {
  std::string name;
  SplatCamera camera;
  std::vector<float> rgb;   // [3,H,W] in [0,1]
  std::vector<float> mask;  // [H,W] 1 where the loss looks, 0 where not (held out); empty: everywhere
  std::vector<float> depth; // [H,W] camera depth to hold the render to (the network's), 0: none; empty: no depth term
  bool pseudo = false;
};

struct SplatFitOptions {
  int steps = 1000;
  int seed = 0;
  double pseudo_share = 0.25;  // of the steps, on pseudo-views (when there are any)
  double pseudo_weight = 1;    // their loss's weight
  double ssim_weight = 0.2;    // loss = (1 - w) L1 + w (1 - SSIM)
  double depth_weight = 0;     // + w |depth - target| / target, where a view has a depth target
  // Densification: every `densify_every` steps from densify_from to densify_until (shares of the
  // steps), Gaussians whose mean screen-space gradient (in 3D Gaussian splatting's units) is above
  // grad_threshold are cloned (small) or split in two (larger than percent_dense of the extent).
  int densify_every = 100;
  double densify_from = 0.1, densify_until = 0.6, grad_threshold = 0.0002, percent_dense = 0.01;
  double min_opacity = 0.005;  // pruned below this
  int max_splats = 400000;
  int opacity_reset_every = 3000;  // opacities held below 0.01 at these steps (inside the densification window)
  // Learning rates (3D Gaussian splatting's): position's times the scene's extent, decayed
  // exponentially to 1 % of it over the steps.
  double lr_position = 1.6e-4, lr_sh_dc = 2.5e-3, lr_sh_rest = 1.25e-4, lr_opacity = 0.05, lr_scale = 5e-3, lr_rotation = 1e-3;
  std::array<float, 3> background{0, 0, 0};
};

// Everything a fit carries from step to step: the Gaussians, Adam's moments, the densification
// statistics and the step.
struct SplatFitState {
  Splats splats;
  SplatGrads adam_m, adam_v;
  std::vector<float> grad_accum, grad_count;  // per Gaussian, since the last densification
  int step = 0;
  double extent = 1;  // the scene's radius (the cameras' spread), for learning rates and splitting
};

struct SplatFitLog {
  int step = 0;
  double loss = 0, psnr = 0, seconds = 0;
  size_t splats = 0;
};

// Runs steps state->step + 1 .. options.steps; `every` is called after each step (log, checkpoint).
// A step whose parameters or gradients are not finite is refused: the state stays as it was before
// it and the fit stops with sparsenvs::Error.
void FitSplats(const std::vector<FitView>& views, const SplatFitOptions& options, SplatFitState* state,
               const std::function<void(const SplatFitState&, const SplatFitLog&)>& every = {});

// The state as a checkpoint ("splats/*", "adam_m/*", "adam_v/*", "stats/*", meta: step, extent) and back.
void PutSplatState(const SplatFitState& state, Checkpoint* checkpoint);
// Throws sparsenvs::Error naming `origin` when an array is missing or of the wrong length.
SplatFitState GetSplatState(const Checkpoint& checkpoint, const std::string& origin);

}  // namespace sparsenvs
