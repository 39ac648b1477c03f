#include "model/sampling.h"

namespace sparsenvs {

torch::Tensor StratifiedDepths(const torch::Tensor& near, const torch::Tensor& far, int64_t n, bool inverse_depth,
                               c10::optional<at::Generator> generator, const torch::Tensor& uniforms) {
  const int64_t r = near.size(0);
  const torch::Tensor offset = uniforms.defined() ? uniforms.to(near.dtype())
                               : generator      ? torch::rand({r, n}, generator, near.options())
                                                : torch::full({r, n}, 0.5, near.options());
  const torch::Tensor t = (torch::arange(n, near.options()).unsqueeze(0) + offset) / static_cast<double>(n);  // [R,N] in (0,1)
  const torch::Tensor a = near.unsqueeze(1), b = far.unsqueeze(1);
  if (inverse_depth) return 1.0 / ((1.0 / a) * (1 - t) + (1.0 / b) * t);
  return a * (1 - t) + b * t;
}

torch::Tensor SamplePositions(const torch::Tensor& z, const torch::Tensor& near, const torch::Tensor& far, bool inverse_depth) {
  const torch::Tensor a = near.unsqueeze(1), b = far.unsqueeze(1);
  const torch::Tensor t = inverse_depth ? (1.0 / a - 1.0 / z) / (1.0 / a - 1.0 / b) : (z - a) / (b - a);
  return t.clamp(0.0, 1.0);
}

torch::Tensor SamplePdf(const torch::Tensor& bins, const torch::Tensor& weights, int64_t n, c10::optional<at::Generator> generator,
                        const torch::Tensor& uniforms) {
  const int64_t r = weights.size(0);
  const torch::Tensor w = weights + 1e-5;
  const torch::Tensor pdf = w / w.sum(1, true);
  const torch::Tensor cdf = torch::cat({torch::zeros({r, 1}, pdf.options()), torch::cumsum(pdf, 1).clamp_max(1.0)}, 1);  // [R,K+1]
  const torch::Tensor u = uniforms.defined() ? uniforms.to(pdf.dtype())
                          : generator        ? torch::rand({r, n}, generator, pdf.options())
                                             : ((torch::arange(n, pdf.options()) + 0.5) / static_cast<double>(n)).expand({r, n}).contiguous();
  // Bin k holds u when cdf[k] <= u < cdf[k+1].
  const torch::Tensor above = torch::searchsorted(cdf, u, /*out_int32=*/false, /*right=*/true).clamp(1, cdf.size(1) - 1);
  const torch::Tensor below = above - 1;
  const torch::Tensor cdf_lo = cdf.gather(1, below), cdf_hi = cdf.gather(1, above);
  const torch::Tensor bin_lo = bins.gather(1, below), bin_hi = bins.gather(1, above);
  const torch::Tensor span = cdf_hi - cdf_lo;
  const torch::Tensor t = torch::where(span > 1e-12, (u - cdf_lo) / span.clamp_min(1e-12), torch::zeros_like(u));
  return bin_lo + t * (bin_hi - bin_lo);
}

}  // namespace sparsenvs
