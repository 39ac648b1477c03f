// The fused view-fusion kernel (model/fused_fusion.h) against LibTorch's operations on the same
// network in double precision: the fused tokens, through every instruction set this CPU runs, and a
// whole render; its GELU against erf; and where it must not run (gradients recorded).
#include "model/fused_fusion.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "tests/model/network_fixtures.h"

namespace sparsenvs {
namespace {
using fixtures::Build;

std::vector<FusionIsa> IsasThisCpuRuns() {
  std::vector<FusionIsa> isas;
  for (FusionIsa isa : {FusionIsa::kBaseline, FusionIsa::kAvx2, FusionIsa::kAvx512})
    if (CpuRunsIsa(isa)) isas.push_back(isa);
  return isas;
}

TEST(FusedFusionTest, GeluMatchesTheErfFormInDouble) {
  std::vector<float> x;
  for (int i = 0; i <= 4000; ++i) x.push_back(-12.0f + 24.0f * static_cast<float>(i) / 4000);
  for (float special : {0.0f, -0.0f, 1e-6f, -1e-6f, 30.0f, -30.0f, 100.0f, -100.0f}) x.push_back(special);
  for (FusionIsa isa : IsasThisCpuRuns()) {
    std::vector<float> y = x;
    KernelGelu(y.data(), static_cast<int64_t>(y.size()), isa);  // a length that is not a multiple of 16: the tail too
    double worst = 0;
    for (size_t i = 0; i < x.size(); ++i) {
      const double xi = x[i], exact = 0.5 * xi * (1 + std::erf(xi / std::sqrt(2.0)));
      worst = std::max(worst, std::abs(y[i] - exact) / std::max(1.0, std::abs(xi)));
    }
    // erf's polynomial is good to 1.5e-7; float rounding adds a few 1e-8.
    EXPECT_LT(worst, 4e-7) << "instruction set " << static_cast<int>(isa);
  }
}

NetworkConfig KernelConfig(int layers, bool pixel_colours) {
  NetworkConfig c = fixtures::TinyConfig();
  c.fusion_dim = kFusedFusionDim, c.fusion_heads = 4, c.ray_heads = 4, c.fusion_layers = layers;
  c.pixel_colours = pixel_colours;
  return c;
}

// Both networks' weights moved by the same random amounts, so that the layer norms' gains and
// biases and the class token are not their initial 1, 0 and ~0.
void Perturb(fixtures::Fixture* a, fixtures::Fixture* b) {
  torch::NoGradGuard no_grad;
  const auto pa = a->network->named_parameters(), pb = b->network->named_parameters();
  int64_t seed = 100;
  for (const auto& item : pa) {
    torch::manual_seed(seed++);
    const torch::Tensor noise = 0.3 * torch::randn(item.value().sizes());
    item.value().add_(noise.to(item.value().dtype()));
    pb[item.key()].add_(noise.to(pb[item.key()].dtype()));
  }
  for (fixtures::Fixture* f : {a, b}) {
    const SourceViews& s = f->sources;
    f->sources = f->network->Encode(s.images, s.intrinsics, s.rotation, s.translation);
  }
}

struct Samples {
  torch::Tensor points, directions;
};

Samples RaySamples(int rays, int per_ray, torch::Dtype dtype) {
  const RayBatch r = fixtures::TargetRays(rays, 1, dtype);
  // Past the rays' far bound too, where fewer sources (or none) see the samples.
  RayBatch longer = r;
  longer.far = r.far * 3;
  torch::Tensor points = fixtures::SamplePoints(longer, per_ray).reshape({-1, 3});
  torch::Tensor directions = r.directions.repeat_interleave(per_ray, 0);
  // And a few far to the side, where no source looks.
  const torch::Tensor aside = torch::tensor({50.0, 0.0, 0.0}, points.options()) + points.narrow(0, 0, 7);
  return {torch::cat({points, aside}), torch::cat({directions, directions.narrow(0, 0, 7)})};
}

SampleFeatures Fuse(fixtures::Fixture& f, const Samples& s, bool fused) {
  torch::NoGradGuard no_grad;
  const FusedFusionScope scope(fused);
  return f.network->FuseSamples(f.sources, s.points, s.directions, /*skip_unseen=*/false);
}

TEST(FusedFusionTest, TokensMatchLibTorchInDoubleForEveryLayerCountAndViewCount) {
  for (int layers : {1, 2, 3})
    for (bool colours : {false, true})
      for (int views : {2, 3, 6}) {
        SCOPED_TRACE(testing::Message() << layers << " layers, pixel colours " << colours << ", " << views << " views");
        fixtures::Fixture single = Build(views, torch::kFloat32, 1.0, KernelConfig(layers, colours));
        fixtures::Fixture exact = Build(views, torch::kFloat64, 1.0, KernelConfig(layers, colours));
        Perturb(&single, &exact);
        const SampleFeatures reference = Fuse(exact, RaySamples(64, 24, torch::kFloat64), false);
        const Samples s = RaySamples(64, 24, torch::kFloat32);
        const SampleFeatures kernel = Fuse(single, s, true), torch_float = Fuse(single, s, false);
        // The case mix the kernel must handle: samples every view sees, some views see, none sees.
        const torch::Tensor count = reference.count;
        ASSERT_GT((count == views).sum().item<int64_t>(), 0);
        ASSERT_GT(((count > 0) & (count < views)).sum().item<int64_t>(), 0);
        ASSERT_GT((count == 0).sum().item<int64_t>(), 0);
        const torch::Tensor expected = reference.fused.to(torch::kFloat);
        const double scale = expected.abs().max().item<double>();
        ASSERT_GT(scale, 0.5);
        const double kernel_error = (kernel.fused - expected).abs().max().item<double>() / scale;
        const double torch_error = (torch_float.fused - expected).abs().max().item<double>() / scale;
        // Float rounding through up to 3 layers of these perturbed weights: LibTorch's own float
        // path is 4e-6 to 1e-5 of the tokens' range from double here, and so is the kernel.
        EXPECT_LT(kernel_error, 3e-5);
        EXPECT_LT(kernel_error, 2 * torch_error + 1e-6);
        EXPECT_TRUE(torch::all(kernel.fused.index({count == 0}) == 0).item<bool>()) << "a sample no view sees gets a token";
      }
}

TEST(FusedFusionTest, EveryInstructionSetGivesTheSameTokens) {
  fixtures::Fixture f = Build(3, torch::kFloat32, 1.0, KernelConfig(2, true));
  fixtures::Fixture unused = Build(1, torch::kFloat32, 1.0, KernelConfig(2, true));
  Perturb(&f, &unused);
  torch::manual_seed(3);
  const int64_t m = 1000, v = 3, d = f.network->config.feature_dim;  // not a multiple of the 16-sample block
  FusionInputs in;
  in.f_rows = torch::randn({m * v, d});
  in.mean_var = torch::cat({torch::randn({m, d}), torch::rand({m, d})}, 1);
  in.colour_rows = torch::randn({m * v, 3});
  in.colour_stats = torch::rand({m, 6});
  in.ignore_views = torch::rand({m, v}) < 0.3;
  const FusionWeights w = f.network->FusionWeightsForKernel();
  const torch::Tensor best = FusedViewFusion(w, in);
  for (FusionIsa isa : IsasThisCpuRuns()) {
    const torch::Tensor other = FusedViewFusion(w, in, isa);
    EXPECT_LT((other - best).abs().max().item<double>(), 1e-5 * best.abs().max().item<double>()) << "instruction set " << static_cast<int>(isa);
  }
  const torch::Tensor unseen = in.ignore_views.all(1);
  ASSERT_GT(unseen.sum().item<int64_t>(), 0);
  EXPECT_TRUE(torch::all(best.index({unseen}) == 0).item<bool>());
}

TEST(FusedFusionTest, ARenderMatchesLibTorchsAndTrainingNeverUsesTheKernel) {
  fixtures::Fixture f = Build(3, torch::kFloat32, 1.0, KernelConfig(2, true));
  fixtures::Fixture unused = Build(1, torch::kFloat32, 1.0, KernelConfig(2, true));
  Perturb(&f, &unused);
  const RayBatch rays = fixtures::TargetRays(128, 1, torch::kFloat32);
  RenderOptions options;
  options.coarse_samples = 16, options.fine_samples = 16;
  RenderOutput kernel, plain;
  {
    torch::NoGradGuard no_grad;
    kernel = RenderRays(f.network, f.sources, rays, options);
    options.fused_fusion = false;
    plain = RenderRays(f.network, f.sources, rays, options);
  }
  const double colour = (kernel.fine.rgb - plain.fine.rgb).abs().max().item<double>();
  EXPECT_GT(colour, 0) << "the kernel did not run";
  EXPECT_LT(colour, 1e-4);
  EXPECT_LT((kernel.fine.depth - plain.fine.depth).abs().max().item<double>(), 1e-4 * (rays.far - rays.near).max().item<double>());
  // With gradients recorded the switch is ignored: the render is LibTorch's, bit for bit, and
  // the fusion's weights get gradients.
  const RenderOutput recorded = RenderRays(f.network, f.sources, rays, options);
  options.fused_fusion = true;
  const RenderOutput training = RenderRays(f.network, f.sources, rays, options);
  EXPECT_TRUE(torch::equal(training.fine.rgb, recorded.fine.rgb));
  RenderLoss(training, torch::zeros_like(plain.fine.rgb)).backward();
  const torch::Tensor grad = f.network->fusion_in->weight.grad();
  ASSERT_TRUE(grad.defined());
  EXPECT_GT(grad.abs().sum().item<double>(), 0);
}

TEST(FusedFusionTest, RefusesWhatItCannotTake) {
  fixtures::Fixture f = Build(3, torch::kFloat32, 1.0, KernelConfig(1, false));
  const FusionWeights w = f.network->FusionWeightsForKernel();
  const int64_t d = f.network->config.feature_dim;
  auto inputs = [&](int64_t m, int64_t v) {
    FusionInputs in;
    in.f_rows = torch::zeros({m * v, d});
    in.mean_var = torch::zeros({m, 2 * d});
    in.ignore_views = torch::zeros({m, v}, torch::kBool);
    return in;
  };
  EXPECT_EQ(FusedViewFusion(w, inputs(5, 15)).sizes(), (std::vector<int64_t>{5, kFusedFusionDim}));
  EXPECT_THROW(FusedViewFusion(w, inputs(5, 16)), std::invalid_argument);
  FusionInputs wrong = inputs(5, 3);
  wrong.mean_var = torch::zeros({5, d});
  EXPECT_THROW(FusedViewFusion(w, wrong), std::invalid_argument);
  FusionWeights none = w;
  none.layers.clear();
  EXPECT_THROW(FusedViewFusion(none, inputs(5, 3)), std::invalid_argument);
}

}  // namespace
}  // namespace sparsenvs
