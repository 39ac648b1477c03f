#include "model/volume_rendering.h"

namespace sparsenvs {

CompositeOutput Composite(const torch::Tensor& sigma, const torch::Tensor& rgb, const torch::Tensor& z) {
  TORCH_CHECK(sigma.dim() == 2 && rgb.dim() == 3 && rgb.size(2) == 3 && z.sizes() == sigma.sizes() &&
                  rgb.size(0) == sigma.size(0) && rgb.size(1) == sigma.size(1),
              "Composite: expected sigma [R,N], rgb [R,N,3], z [R,N]; got ", sigma.sizes(), ", ", rgb.sizes(), ", ", z.sizes());
  const torch::Tensor alpha = 1 - torch::exp(-sigma);                                   // eq. (8)
  // eq. (9): the exclusive sum is the inclusive one shifted right by one sample.
  const torch::Tensor inclusive = torch::cumsum(sigma, 1);
  const torch::Tensor exclusive = torch::cat({torch::zeros_like(sigma.narrow(1, 0, 1)), inclusive.narrow(1, 0, sigma.size(1) - 1)}, 1);
  const torch::Tensor transmittance = torch::exp(-exclusive);
  CompositeOutput out;
  out.weights = transmittance * alpha;
  out.rgb = (out.weights.unsqueeze(-1) * rgb).sum(1);
  out.opacity = out.weights.sum(1);
  out.depth = (out.weights * z).sum(1) / out.opacity.clamp_min(1e-10);
  out.z = z;
  return out;
}

}  // namespace sparsenvs
