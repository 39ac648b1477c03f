#pragma once
// A training or fine-tune step's forward and backward, its rays spread over threads.
#include <torch/torch.h>

#include <functional>
#include <vector>

#include "model/network.h"
#include "model/renderer.h"

namespace sparsenvs {

// The loss of rays [from, to) of a batch given what they rendered: a mean over those rays.
using RayLoss = std::function<torch::Tensor(const RenderOutput& out, int64_t from, int64_t to)>;

struct StepOutput {
  torch::Tensor loss;  // the batch's loss, detached
  torch::Tensor rgb;   // [R,3] the best colours of every ray, detached
};
// One step's forward and backward with the rays in `threads` contiguous parts, each part's
// per-ray network run serially on its own thread. The feature net stays on the calling thread: its
// convolutions run in oneDNN, which was far slower called from these threads (one source each: 10
// steps had not finished after 9 min). A thread takes its gradients with autograd::grad, so no
// tensor is accumulated into from two threads; they are summed in thread order into the
// parameters' .grad, which makes a step deterministic for a given thread count, and the feature
// maps' summed gradient then flows back through the feature net once. Up to float rounding this is
// the gradient of the whole batch's graph: each part's loss is weighted by its share of the rays.
// s: the sources, their feature maps with the feature net's graph when it learns; rays with their
// jitter uniforms set (the generator is not used here); loss: the parts' losses.
// The gradients are added to the parameters' .grad (per_ray: the trained parameters outside the
// feature net; the feature net's by its backward), so zero them before a step's first call.
StepOutput StepOnThreads(Network& network, SourceViews s, const RayBatch& rays, const RayLoss& loss, const RenderOptions& render,
                         const std::vector<torch::Tensor>& per_ray, int threads);
// The same with eq. (10)'s loss (RenderLoss) against colours [R,3].
StepOutput StepOnThreads(Network& network, SourceViews s, const RayBatch& rays, const torch::Tensor& colours, const RenderOptions& render,
                         const std::vector<torch::Tensor>& per_ray, int threads);

}  // namespace sparsenvs
