#pragma once
// The extra terms of a few-view fine-tune (docs/training.md, "Fine-tuning"): depth from the sfm
// points, and priors on views between and around the sources that need no photo.
#include <torch/torch.h>

#include <vector>

#include "io/camera.h"
#include "pipeline/render/training_data.h"

namespace sparsenvs {

// A depth's position in the sampling interval [near, far]: 0 at near, 1 at far, linear in inverse
// depth where the scene samples in inverse depth (forward-facing), else in depth.
torch::Tensor DepthCoordinate(const torch::Tensor& depth, double near, double far, bool inverse_depth);

// Per ray [R]: confidence-weighted robust error between a rendered depth and an sfm point's depth,
// both as DepthCoordinate, smooth L1 with its quadratic part below `delta` (a ray of weight 0
// adds nothing). The rendered depth is first clamped to [near, far]: on a ray with almost no
// opacity the expected depth is ill-defined (near 0), and its inverse would dwarf every other term.
torch::Tensor PointDepthError(const torch::Tensor& depth, const torch::Tensor& target, const torch::Tensor& weight, double near,
                              double far, bool inverse_depth, double delta = 0.02);

// Per ray [R]: the confidence-weighted share of a ray's weight [R,N] at sample depths z [R,N] that
// lies away from the point's depth: 1 - sum_n w_n exp(-(s_n - s)^2 / (2 width^2)) in DepthCoordinate
// s; 0 when all of it is at the point, 1 when none is (bounded, and it moves weight towards the
// point even on a ray that has none yet, where the expected depth says nothing).
torch::Tensor PointMassError(const torch::Tensor& weights, const torch::Tensor& z, const torch::Tensor& target, const torch::Tensor& weight,
                             double near, double far, bool inverse_depth, double width = 0.02);

// Per patch [P]: the mean squared difference between neighbouring pixels (right and down) of a
// value given for P square patches of side `side`, pixel rows in order ([P * side * side]).
torch::Tensor PatchRoughness(const torch::Tensor& values, int side);

// Pixel centres [count * side * side, 2] of `count` square patches of side `side` at uniformly
// drawn positions inside a width x height image, each patch's rows in order.
torch::Tensor PatchPixels(int width, int height, int count, int side, at::Generator& generator);

// The pose at t on the way from a to b: centre linear in t, rotation by slerp (t outside [0, 1]
// goes on past a or b).
Rigid3 PoseBetween(const Rigid3& a, const Rigid3& b, double t);

// The `count` views of the scene nearest to a camera at `pose` (by the scene's kind, as
// NearestViews ranks them), nearest first.
std::vector<int> ViewsNearestPose(const TrainingScene& scene, const Rigid3& pose, int count);

}  // namespace sparsenvs
