#pragma once
// Sample placement along rays: stratified coarse samples and importance-sampled fine ones.
#include <torch/torch.h>

namespace sparsenvs {

// N depths per ray in [near, far]: linear in inverse depth (forward-facing scenes) or in depth
// (360 degree scenes). With `uniforms` ([R,N] in [0,1)) or `generator` each sample is jittered
// inside its bin; without either, bin midpoints. near, far: [R] -> [R,N], increasing along each ray.
torch::Tensor StratifiedDepths(const torch::Tensor& near, const torch::Tensor& far, int64_t n, bool inverse_depth,
                               c10::optional<at::Generator> generator = c10::nullopt, const torch::Tensor& uniforms = {});

// Where depths z [R,N] lie on their rays: t in [0,1] from near to far ([R] each), in the coordinate
// StratifiedDepths spaces evenly (so its samples sit at (i + offset) / N). Clamped to [0,1].
torch::Tensor SamplePositions(const torch::Tensor& z, const torch::Tensor& near, const torch::Tensor& far, bool inverse_depth);

// n samples from the piecewise-constant pdf over `bins` ([R,K+1], increasing) with `weights`
// ([R,K] >= 0; each row normalised after adding 1e-5, so empty rays sample uniformly). Inverse
// transform of uniform u: `uniforms` ([R,n]) where given, else random with a generator, else
// stratified midpoints. -> [R,n]
torch::Tensor SamplePdf(const torch::Tensor& bins, const torch::Tensor& weights, int64_t n,
                        c10::optional<at::Generator> generator = c10::nullopt, const torch::Tensor& uniforms = {});

}  // namespace sparsenvs
