#pragma once
// NeRF volume rendering as the paper writes it (eqs. 8-9): sigma already absorbs the step length.
#include <torch/torch.h>

namespace sparsenvs {

struct CompositeOutput {
  torch::Tensor rgb;      // [R,3]
  torch::Tensor depth;    // [R]   expected depth sum_n w_n z_n, divided by the opacity
  torch::Tensor opacity;  // [R]   sum_n w_n = 1 - T_{N+1}
  torch::Tensor weights;  // [R,N] w_n = T_n alpha_n
  torch::Tensor z;        // [R,N] the samples' depths
};

// alpha_n = 1 - exp(-sigma_n); T_n = exp(-sum_{j<n} sigma_j), an exclusive cumulative sum in log
// space (never a product of 1 - alpha, which underflows and has poor gradients near alpha = 1).
// sigma: [R,N] >= 0, rgb: [R,N,3], z: [R,N] -> CompositeOutput
CompositeOutput Composite(const torch::Tensor& sigma, const torch::Tensor& rgb, const torch::Tensor& z);

}  // namespace sparsenvs
