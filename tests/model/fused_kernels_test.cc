// The fused view-fusion kernel (model/fused_kernels.h) against LibTorch's operations on the same
// network in double precision: the fused tokens, through every instruction set this CPU runs, and a
// whole render; its GELU against erf; and where it must not run (gradients recorded).
#include "model/fused_kernels.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "tests/model/network_fixtures.h"

namespace sparsenvs {
namespace {
using fixtures::Build;

TEST(FusedKernelsTest, GeluMatchesTheErfFormInDouble) {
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
  c.fusion_dim = kFusedFusionDim, c.fusion_heads = 4, c.ray_heads = 4, c.fusion_layers = layers, c.density_hidden = 64;
  c.color_hidden = 32;
  c.pixel_colours = pixel_colours;
  return c;
}

// A network's weights (and its twin's, when given, by the same random amounts) moved, so that the
// layer norms' gains and biases and the class token are not their initial 1, 0 and ~0.
void Perturb(fixtures::Fixture* a, fixtures::Fixture* b = nullptr, double amount = 0.3) {
  torch::NoGradGuard no_grad;
  int64_t seed = 100;
  for (const auto& item : a->network->named_parameters()) {
    torch::manual_seed(seed++);
    const torch::Tensor noise = amount * torch::randn(item.value().sizes());
    for (fixtures::Fixture* f : {a, b})
      if (f) {
        torch::Tensor p = f->network->named_parameters()[item.key()];
        p.add_(noise.to(p.dtype()));
      }
  }
  for (fixtures::Fixture* f : {a, b})
    if (f) {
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
  const FusedKernelScope scope(fused);
  return f.network->FuseSamples(f.sources, s.points, s.directions, /*skip_unseen=*/false);
}

TEST(FusedKernelsTest, TokensAndColoursMatchLibTorchInDoubleForEveryLayerCountAndViewCount) {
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
        EXPECT_FALSE(torch::equal(kernel.fused, torch_float.fused)) << "the fusion kernel did not run";
        EXPECT_LT(kernel_error, 3e-5);
        EXPECT_LT(kernel_error, 2 * torch_error + 1e-6);
        EXPECT_TRUE(torch::all(kernel.fused.index({count == 0}) == 0).item<bool>()) << "a sample no view sees gets a token";
        // The colour head, in its own kernel: colours in [0, 1]. The perturbed weights give large
        // blend logits, whose softmax takes float's rounding to ~1e-4 in LibTorch's path too.
        const torch::Tensor expected_rgb = reference.rgb.to(torch::kFloat);
        const double rgb_error = (kernel.rgb - expected_rgb).abs().max().item<double>();
        EXPECT_LT(rgb_error, 1e-3);
        EXPECT_LT(rgb_error, 2 * (torch_float.rgb - expected_rgb).abs().max().item<double>() + 1e-6);
        EXPECT_TRUE(torch::all(kernel.rgb.index({count == 0}) == 0).item<bool>()) << "a sample no view sees gets a colour";
        EXPECT_GT((kernel.rgb - torch_float.rgb).abs().max().item<double>(), 0) << "the colour kernel did not run";
      }
}

TEST(FusedKernelsTest, EveryInstructionSetGivesTheSameTokensAndColours) {
  fixtures::Fixture f = Build(3, torch::kFloat32, 1.0, KernelConfig(2, true));
  Perturb(&f);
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
  // The colour head too.
  const torch::Tensor colours = torch::rand({m, v, 3}), points = torch::randn({m, 3}), directions = torch::randn({m, 3});
  const torch::Tensor centres = f.sources.centres;
  const ColourWeights cw = f.network->ColourWeightsForKernel();
  const torch::Tensor best_rgb = FusedColourBlend(cw, in, colours, points, directions, centres);
  for (FusionIsa isa : IsasThisCpuRuns()) {
    const torch::Tensor other = FusedColourBlend(cw, in, colours, points, directions, centres, isa);
    EXPECT_LT((other - best_rgb).abs().max().item<double>(), 1e-5) << "instruction set " << static_cast<int>(isa);
  }
  EXPECT_TRUE(torch::all(best_rgb.index({unseen}) == 0).item<bool>());
}

// Tokens for R rays of N samples and each sample's view count: some samples unseen, and the last
// ray unseen throughout.
struct RayTokens {
  torch::Tensor tokens, count, position;
};
RayTokens RandomRayTokens(int64_t r, int64_t n, int64_t views) {
  torch::manual_seed(21);
  RayTokens t;
  t.tokens = torch::randn({r, n, kFusedFusionDim});
  t.count = torch::randint(0, views + 1, {r, n}).to(torch::kFloat);
  t.count[r - 1] = 0;
  t.position = std::get<0>(torch::rand({r, n}).sort(1));
  return t;
}

TEST(FusedKernelsTest, DensityMatchesLibTorchInDoubleForEverySampleCount) {
  for (int hidden : {32, 64})
    for (int frequencies : {0, 4}) {
      NetworkConfig c = KernelConfig(1, false);
      c.density_hidden = hidden, c.ray_position_frequencies = frequencies;
      fixtures::Fixture single = Build(3, torch::kFloat32, 1.0, c), exact = Build(3, torch::kFloat64, 1.0, c);
      Perturb(&single, &exact);
      for (int64_t n : {1, 5, 40, 64, 97}) {
        SCOPED_TRACE(testing::Message() << "hidden " << hidden << ", position frequencies " << frequencies << ", " << n << " samples");
        const RayTokens t = RandomRayTokens(9, n, 3);
        torch::NoGradGuard no_grad;
        const torch::Tensor reference =
            exact.network->Density(t.tokens.to(torch::kDouble), t.count.to(torch::kDouble), t.position.to(torch::kDouble)).to(torch::kFloat);
        torch::Tensor kernel, torch_float;
        {
          const FusedKernelScope on(true);
          kernel = single.network->Density(t.tokens, t.count, t.position);
        }
        torch_float = single.network->Density(t.tokens, t.count, t.position);
        ASSERT_TRUE(fixtures::AllFinite(kernel));
        EXPECT_FALSE(torch::equal(kernel, torch_float)) << "the density kernel did not run";
        const double scale = reference.abs().max().item<double>();
        ASSERT_GT(scale, 0.1);
        const double kernel_error = (kernel - reference).abs().max().item<double>() / scale;
        const double torch_error = (torch_float - reference).abs().max().item<double>() / scale;
        EXPECT_LT(kernel_error, 3e-5);
        EXPECT_LT(kernel_error, 2 * torch_error + 1e-6);
        EXPECT_TRUE(torch::all(kernel.index({t.count == 0}) == 0).item<bool>()) << "an unseen sample has density";
      }
    }
}

TEST(FusedKernelsTest, EveryInstructionSetGivesTheSameDensity) {
  fixtures::Fixture f = Build(3, torch::kFloat32, 1.0, KernelConfig(1, false));
  Perturb(&f);
  const RayTokens t = RandomRayTokens(33, 40, 3);
  const DensityWeights w = f.network->DensityWeightsForKernel();
  const torch::Tensor best = FusedDensity(w, t.tokens, t.count > 0);
  for (FusionIsa isa : IsasThisCpuRuns()) {
    const torch::Tensor other = FusedDensity(w, t.tokens, t.count > 0, isa);
    EXPECT_LT((other - best).abs().max().item<double>(), 1e-5 * best.abs().max().item<double>()) << "instruction set " << static_cast<int>(isa);
  }
}

TEST(FusedKernelsTest, ARenderIsAsCloseToDoubleAsLibTorchsAndTrainingNeverUsesTheKernels) {
  fixtures::Fixture f = Build(3, torch::kFloat32, 1.0, KernelConfig(2, true));
  fixtures::Fixture exact = Build(3, torch::kFloat64, 1.0, KernelConfig(2, true));
  Perturb(&f, &exact, 0.05);
  const RayBatch rays = fixtures::TargetRays(128, 1, torch::kFloat32);
  RenderOptions options;
  options.coarse_samples = 16, options.fine_samples = 16;
  RenderOutput kernel, plain, reference;
  {
    torch::NoGradGuard no_grad;
    reference = RenderRays(exact.network, exact.sources, fixtures::TargetRays(128, 1, torch::kFloat64), options);
    kernel = RenderRays(f.network, f.sources, rays, options);
    options.fused_kernels = false;
    plain = RenderRays(f.network, f.sources, rays, options);
  }
  // Depth is compared on the rays that hold a surface (the depth of a nearly empty ray is not
  // well defined); with these weights that is most of them.
  const torch::Tensor solid = reference.fine.opacity > 0.5;
  ASSERT_GT(solid.sum().item<int64_t>(), 64);
  auto error = [&](const torch::Tensor& a, const torch::Tensor& b) { return (a.to(torch::kDouble) - b).index({solid}).abs().max().item<double>(); };
  EXPECT_GT((kernel.fine.rgb - plain.fine.rgb).abs().max().item<double>(), 0) << "the kernels did not run";
  EXPECT_LT(error(kernel.fine.rgb, reference.fine.rgb), 2 * error(plain.fine.rgb, reference.fine.rgb) + 1e-6);
  EXPECT_LT(error(kernel.fine.opacity, reference.fine.opacity), 2 * error(plain.fine.opacity, reference.fine.opacity) + 1e-6);
  EXPECT_LT(error(kernel.fine.depth, reference.fine.depth), 2 * error(plain.fine.depth, reference.fine.depth) + 1e-5);
  EXPECT_LT(error(kernel.fine.rgb, reference.fine.rgb), 1e-4);
  // With gradients recorded the switch is ignored: the render is LibTorch's, bit for bit, and
  // the fusion's weights get gradients.
  const RenderOutput recorded = RenderRays(f.network, f.sources, rays, options);
  options.fused_kernels = true;
  const RenderOutput training = RenderRays(f.network, f.sources, rays, options);
  EXPECT_TRUE(torch::equal(training.fine.rgb, recorded.fine.rgb));
  RenderLoss(training, torch::zeros_like(plain.fine.rgb)).backward();
  const torch::Tensor grad = f.network->fusion_in->weight.grad();
  ASSERT_TRUE(grad.defined());
  EXPECT_GT(grad.abs().sum().item<double>(), 0);
}

TEST(FusedKernelsTest, AFineTuneOfTheColourHeadRunsTheFrozenPartsInTheKernels) {
  fixtures::Fixture f = Build(3, torch::kFloat32, 1.0, KernelConfig(2, true));
  Perturb(&f, nullptr, 0.05);
  // As `finetune --learn color_in,color_mlp` leaves the network: only the colour head learns.
  std::vector<torch::Tensor> learnt;
  for (const auto& item : f.network->named_parameters()) {
    const bool colour_head = item.key().rfind("color_", 0) == 0;
    item.value().set_requires_grad(colour_head);
    if (colour_head) learnt.push_back(item.value());
  }
  {
    torch::NoGradGuard no_grad;
    const SourceViews& s = f.sources;
    f.sources = f.network->Encode(s.images, s.intrinsics, s.rotation, s.translation);
  }
  const RayBatch rays = fixtures::TargetRays(64, 1, torch::kFloat32);
  RenderOptions options;
  options.coarse_samples = 16, options.fine_samples = 16;
  auto step = [&](bool fused, torch::Tensor* rgb) {
    options.fused_kernels = fused;
    const RenderOutput out = RenderRays(f.network, f.sources, rays, options);
    *rgb = out.fine.rgb.detach();
    return torch::autograd::grad({RenderLoss(out, torch::full_like(out.fine.rgb, 0.5))}, learnt);
  };
  torch::Tensor rgb_kernel, rgb_plain;
  const auto grad_kernel = step(true, &rgb_kernel), grad_plain = step(false, &rgb_plain);
  // The frozen fusion ran in its kernel with gradients recorded for the colour head.
  const Samples samples = RaySamples(32, 8, torch::kFloat32);
  torch::Tensor tokens[2];
  for (bool fused : {false, true}) {
    const FusedKernelScope scope(fused);
    tokens[fused] = f.network->FuseSamples(f.sources, samples.points, samples.directions).fused;
  }
  EXPECT_FALSE(torch::equal(tokens[0], tokens[1])) << "the fusion kernel did not run";
  EXPECT_LT((tokens[0] - tokens[1]).abs().max().item<double>(), 1e-4 * tokens[0].abs().max().item<double>());
  // The fusion and the density ran in the kernels (float rounding apart from LibTorch's), the
  // colour head in LibTorch with its gradient.
  EXPECT_FALSE(torch::equal(rgb_kernel, rgb_plain)) << "the kernels did not run";
  EXPECT_LT((rgb_kernel - rgb_plain).abs().max().item<double>(), 1e-4);
  double scale = 0;
  for (const torch::Tensor& g : grad_plain) scale = std::max(scale, g.abs().max().item<double>());
  ASSERT_GT(scale, 0);
  for (size_t i = 0; i < learnt.size(); ++i) EXPECT_LT((grad_kernel[i] - grad_plain[i]).abs().max().item<double>(), 1e-3 * scale);
}

TEST(FusedKernelsTest, RefusesWhatItCannotTake) {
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
