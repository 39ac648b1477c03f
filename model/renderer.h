#pragma once
// Coarse-to-fine rendering of ray batches with the network (DESIGN §4.6).
#include <torch/torch.h>

#include "model/network.h"
#include "model/volume_rendering.h"

namespace sparsenvs {

struct RayBatch {
  torch::Tensor origins;     // [R,3]
  torch::Tensor directions;  // [R,3]; sample depth z means the point origin + z * direction
  torch::Tensor near, far;   // [R]
};

struct RenderOptions {
  int coarse_samples = 48;
  int fine_samples = 48;
  bool inverse_depth = true;                  // forward-facing scenes; false for 360 degree scenes
  c10::optional<at::Generator> generator;     // jittered samples (training); none: deterministic
};

struct RenderOutput {
  CompositeOutput coarse;
  CompositeOutput fine;  // undefined tensors when fine_samples == 0
  // The result to show: fine when there is a fine pass, else coarse.
  const CompositeOutput& best() const { return fine.rgb.defined() ? fine : coarse; }
};

// The fine pass evaluates the coarse and the importance samples together, sorted by depth.
RenderOutput RenderRays(Network& network, const SourceViews& sources, const RayBatch& rays, const RenderOptions& options);
// eq. (10): MSE of the coarse plus MSE of the fine colours against target [R,3].
torch::Tensor RenderLoss(const RenderOutput& output, const torch::Tensor& target);

}  // namespace sparsenvs
