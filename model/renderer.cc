#include "model/renderer.h"

#include "model/sampling.h"

namespace sparsenvs {
namespace {

CompositeOutput RenderAt(Network& network, const SourceViews& sources, const RayBatch& rays, const torch::Tensor& z) {
  const torch::Tensor points = rays.origins.unsqueeze(1) + z.unsqueeze(-1) * rays.directions.unsqueeze(1);  // [R,N,3]
  const SampleOutput samples = network->forward(sources, points, rays.directions);
  return Composite(samples.sigma, samples.rgb, z);
}

}  // namespace

RenderOutput RenderRays(Network& network, const SourceViews& sources, const RayBatch& rays, const RenderOptions& options) {
  RenderOutput out;
  const torch::Tensor z_coarse = StratifiedDepths(rays.near, rays.far, options.coarse_samples, options.inverse_depth, options.generator);
  out.coarse = RenderAt(network, sources, rays, z_coarse);
  if (options.fine_samples > 0) {
    const int64_t n = z_coarse.size(1);
    // Each coarse sample owns the interval between the midpoints to its neighbours.
    const torch::Tensor mids = 0.5 * (z_coarse.narrow(1, 1, n - 1) + z_coarse.narrow(1, 0, n - 1));
    const torch::Tensor bins = torch::cat({z_coarse.narrow(1, 0, 1), mids, z_coarse.narrow(1, n - 1, 1)}, 1);
    const torch::Tensor z_fine = SamplePdf(bins, out.coarse.weights.detach(), options.fine_samples, options.generator);
    const torch::Tensor z_all = std::get<0>(torch::sort(torch::cat({z_coarse, z_fine.detach()}, 1), 1));
    out.fine = RenderAt(network, sources, rays, z_all);
  }
  return out;
}

torch::Tensor RenderLoss(const RenderOutput& output, const torch::Tensor& target) {
  torch::Tensor loss = torch::mse_loss(output.coarse.rgb, target);
  if (output.fine.rgb.defined()) loss = loss + torch::mse_loss(output.fine.rgb, target);
  return loss;
}

}  // namespace sparsenvs
