// The network of docs/design.md §4 against properties that a wrong implementation breaks: shapes,
// invariance to the order of source views, masking, finite differences, hard geometric cases,
// precision, and the ability to fit a small scene.
#include "model/network.h"

#include <gtest/gtest.h>

#include <cmath>

#include "model/renderer.h"
#include "tests/model/network_fixtures.h"

namespace sparsenvs {
namespace {
using namespace fixtures;

TEST(NetworkTest, ShapesForAnyViewAndRayCount) {
  for (int v : {2, 3, 5}) {
    Fixture f = Build(v);
    EXPECT_EQ(f.sources.features.sizes(), (std::vector<int64_t>{v, 8, 8, 10}));  // H/4 x W/4
    for (int r : {1, 7, 64}) {
      const RayBatch rays = TargetRays(r, 1, torch::kFloat32);
      RenderOptions options;
      options.coarse_samples = 12;
      options.fine_samples = 5;
      const RenderOutput out = RenderRays(f.network, f.sources, rays, options);
      EXPECT_EQ(out.coarse.rgb.sizes(), (std::vector<int64_t>{r, 3}));
      EXPECT_EQ(out.coarse.weights.sizes(), (std::vector<int64_t>{r, 12}));
      EXPECT_EQ(out.fine.weights.sizes(), (std::vector<int64_t>{r, 17}));
      EXPECT_EQ(out.fine.depth.sizes(), (std::vector<int64_t>{r}));
      EXPECT_TRUE(AllFinite(out.fine.rgb));
    }
  }
}

// The exact savings (skipping unseen samples, reusing the coarse samples in the fine pass) against
// the plain computation, on rays of which some leave every frustum.
TEST(NetworkTest, ExactSavingsGiveTheSameRenderAndGradients) {
  Fixture f = Build(3, torch::kFloat64);
  RayBatch rays = TargetRays(24, 1, torch::kFloat64);
  rays.directions[0] = torch::tensor({0.0, 0.0, -1.0}, torch::kFloat64);
  rays.far.narrow(0, 1, 5).fill_(40);  // far samples fall outside the images
  RenderOptions plain;
  plain.coarse_samples = 12;
  plain.fine_samples = 8;
  plain.skip_unseen = false;
  plain.reuse_coarse = false;
  RenderOptions fast = plain;
  fast.skip_unseen = true;
  fast.reuse_coarse = true;
  auto run = [&](const RenderOptions& options, RenderOutput* out) {
    f.network->zero_grad();
    const SourceViews s = f.network->Encode(f.sources.images, f.sources.intrinsics, f.sources.rotation, f.sources.translation);
    *out = RenderRays(f.network, s, rays, options);
    (out->fine.rgb.sum() + out->coarse.rgb.sum() + 0.1 * out->fine.depth.sum()).backward();
    std::vector<torch::Tensor> grads;
    for (const auto& p : f.network->parameters()) grads.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
    return grads;
  };
  RenderOutput a, b;
  const std::vector<torch::Tensor> ga = run(plain, &a), gb = run(fast, &b);
  EXPECT_LT((a.fine.rgb - b.fine.rgb).abs().max().item<double>(), 1e-12);
  EXPECT_LT((a.fine.weights - b.fine.weights).abs().max().item<double>(), 1e-12);
  EXPECT_LT((a.coarse.depth - b.coarse.depth).abs().max().item<double>(), 1e-10);
  for (size_t i = 0; i < ga.size(); ++i) EXPECT_LT((ga[i] - gb[i]).abs().max().item<double>(), 1e-10) << "parameter " << i;
  EXPECT_DOUBLE_EQ(a.samples_per_ray, 12 + 20);
  EXPECT_LT(b.samples_per_ray, 12 + 8 - 0.5) << "the fast path should evaluate fewer samples than coarse + fine";
}

// `train --surface-samples`' intervals: each ray's own interval holds all but the given share of its
// fine weight, the margin widens it by the stated amount inside [near, far], a ray under the empty
// opacity gets its whole range, and the surface pass then puts its samples inside (jittered with a
// generator) and learns through them.
TEST(NetworkTest, OwnSurfaceIntervalsHoldTheRaysWeightAndTrainTheSurfacePass) {
  Fixture f = Build(3);
  const RayBatch rays = TargetRays(32, 1, torch::kFloat32);
  RenderOptions options;
  options.coarse_samples = 12;
  options.fine_samples = 8;
  const RenderOutput full = RenderRays(f.network, f.sources, rays, options);
  const torch::Tensor w = full.fine.weights, z = full.fine.z;
  const auto with = [&](double margin, double empty_opacity) {
    RayBatch r = rays;
    SetOwnSurfaceIntervals(f.network, f.sources, &r, options, 0.02, margin, empty_opacity);
    return r;
  };
  const RayBatch tight = with(0, 0);
  const torch::Tensor inside = ((z >= tight.surface_near.unsqueeze(1)) & (z <= tight.surface_far.unsqueeze(1))).to(torch::kFloat);
  const torch::Tensor held = (w * inside).sum(1) / w.sum(1).clamp_min(1e-12);
  EXPECT_GE(held.min().item<double>(), 0.98 - 1e-5) << "all but 2 % of each ray's weight";
  EXPECT_TRUE((tight.surface_far > tight.surface_near).all().item<bool>());

  const RayBatch wide = with(0.5, 0);
  const torch::Tensor pad = 0.5 * (tight.surface_far - tight.surface_near) + 0.5 * 0.01 * (rays.far - rays.near);
  EXPECT_LT((wide.surface_near - torch::maximum(tight.surface_near - pad, rays.near)).abs().max().item<double>(), 1e-5);
  EXPECT_LT((wide.surface_far - torch::minimum(tight.surface_far + pad, rays.far)).abs().max().item<double>(), 1e-5);
  EXPECT_TRUE((wide.surface_near >= rays.near).all().item<bool>() && (wide.surface_far <= rays.far).all().item<bool>());

  const RayBatch whole = with(0, 2);  // no ray is that opaque
  EXPECT_TRUE(torch::equal(whole.surface_near, rays.near) && torch::equal(whole.surface_far, rays.far));

  RenderOptions surface = options;
  surface.surface_samples = 8;
  surface.surface_context = 4;
  surface.generator = at::detail::createCPUGenerator(3);
  const RenderOutput out = RenderRays(f.network, f.sources, wide, surface);
  ASSERT_EQ(out.coarse.z.size(1), 12);
  const torch::Tensor in_interval =
      ((out.coarse.z >= wide.surface_near.unsqueeze(1)) & (out.coarse.z <= wide.surface_far.unsqueeze(1))).sum(1);
  EXPECT_GE(in_interval.min().item<int64_t>(), 8) << "the surface samples lie in the interval";
  f.network->zero_grad();
  out.coarse.rgb.sum().backward();
  double gradient = 0;
  for (const auto& p : f.network->parameters())
    if (p.grad().defined()) gradient += p.grad().abs().sum().item<double>();
  EXPECT_GT(gradient, 0);
}

TEST(NetworkTest, AJointRenderAddsTheSurfacePassInsideTheFinePasssOwnIntervals) {
  Fixture f = Build(3);
  const RayBatch rays = TargetRays(32, 1, torch::kFloat32);
  RenderOptions plain;
  plain.coarse_samples = 12;
  plain.fine_samples = 8;
  RenderOptions surface = plain;
  surface.surface_samples = 6;
  surface.surface_context = 4;
  RenderOptions joint = surface;
  joint.joint_mass = 0.02, joint.joint_margin = 0.3, joint.joint_empty_opacity = 0.01;
  const RenderOutput a = RenderRays(f.network, f.sources, rays, plain);
  const RenderOutput b = RenderRays(f.network, f.sources, rays, joint);
  // The coarse-to-fine pass is as without the surface pass, and the surface pass is the one a ray
  // gets from its own intervals found by a separate render (SetOwnSurfaceIntervals).
  EXPECT_TRUE(torch::allclose(a.fine.rgb, b.fine.rgb, 0, 1e-6));
  EXPECT_TRUE(torch::allclose(a.coarse.rgb, b.coarse.rgb, 0, 1e-6));
  RayBatch own = rays;
  SetOwnSurfaceIntervals(f.network, f.sources, &own, plain, 0.02, 0.3, 0.01);
  const RenderOutput c = RenderRays(f.network, f.sources, own, surface);
  ASSERT_TRUE(b.surface.rgb.defined());
  EXPECT_FALSE(a.surface.rgb.defined() || c.surface.rgb.defined());
  EXPECT_LT((b.surface.rgb - c.coarse.rgb).abs().max().item<float>(), 1e-5);
  EXPECT_LT((b.surface.z - c.coarse.z).abs().max().item<float>(), 1e-5);
  const torch::Tensor target = torch::rand({32, 3}, torch::kFloat32);
  const double expected = (RenderLoss(a, target) + torch::mse_loss(c.coarse.rgb, target)).item<double>();
  EXPECT_NEAR(RenderLoss(b, target).item<double>(), expected, 1e-6);
  f.network->zero_grad();
  b.surface.rgb.sum().backward();
  double gradient = 0;
  for (const auto& p : f.network->parameters())
    if (p.grad().defined()) gradient += p.grad().abs().sum().item<double>();
  EXPECT_GT(gradient, 0) << "the surface pass learns";

  // Jitter drawn beforehand: at 0.5 every sample is at its bin's middle (no jitter), at 0 at its
  // bin's start, so the first surface sample is the interval's near end.
  RayBatch middles = own, starts = own;
  middles.surface_uniforms = torch::full({32, 10}, 0.5);
  starts.surface_uniforms = torch::zeros({32, 10});
  torch::NoGradGuard no_grad;
  EXPECT_LT((RenderRays(f.network, f.sources, middles, surface).coarse.rgb - c.coarse.rgb).abs().max().item<float>(), 1e-6);
  const torch::Tensor z = RenderRays(f.network, f.sources, starts, surface).coarse.z;
  const torch::Tensor at_near = std::get<0>((z - own.surface_near.unsqueeze(1)).abs().min(1));
  EXPECT_LT(at_near.max().item<float>(), 1e-5);
  middles.surface_uniforms = torch::zeros({32, 9});
  EXPECT_THROW(RenderRays(f.network, f.sources, middles, surface), c10::Error);  // a caller's mistake, not the user's
}

TEST(NetworkTest, RaysLeftOutOfTheFinePassKeepTheirCoarseResult) {
  Fixture f = Build(3);
  RayBatch rays = TargetRays(32, 1, torch::kFloat32);
  rays.directions.narrow(0, 0, 8).copy_(torch::tensor({0.0f, 0.0f, -1.0f}).expand({8, 3}));  // no view sees these: opacity 0
  torch::NoGradGuard no_grad;
  RenderOptions full;
  full.coarse_samples = 12;
  full.fine_samples = 8;
  full.skip_unseen = false;  // count every sample of the rays that get a fine pass
  RenderOptions skip = full;
  skip.empty_ray_opacity = 1e-3;
  const RenderOutput a = RenderRays(f.network, f.sources, rays, full), b = RenderRays(f.network, f.sources, rays, skip);
  const torch::Tensor empty = a.coarse.opacity < 1e-3;
  ASSERT_GE(empty.sum().item<int64_t>(), 8);
  ASSERT_LT(empty.sum().item<int64_t>(), 32);
  EXPECT_TRUE(torch::equal(b.fine.rgb.index({empty}), b.coarse.rgb.index({empty})));
  EXPECT_LT((a.fine.rgb.index({~empty}) - b.fine.rgb.index({~empty})).abs().max().item<float>(), 1e-6);
  EXPECT_LT(b.samples_per_ray, a.samples_per_ray);
}

// 24 rays of which no view sees the first 4, and the network made a thin scene (softplus of about
// -4 per sample), so that the other rays are partly transparent.
RayBatch PartlyTransparentRays(Fixture& f) {
  RayBatch rays = TargetRays(24, 1, torch::kFloat64);
  rays.directions.narrow(0, 0, 4).copy_(torch::tensor({0.0, 0.0, -1.0}).expand({4, 3}));
  torch::NoGradGuard no_grad;
  for (auto& p : f.network->density_mlp->named_parameters())
    if (p.key() == "6.weight") p.value().mul_(0.1);
    else if (p.key() == "6.bias") p.value().fill_(-4);
  return rays;
}

TEST(NetworkTest, WhatARayLeavesTransparentTakesTheBackground) {
  Fixture f = Build(3, torch::kFloat64);
  const RayBatch rays = PartlyTransparentRays(f);
  RenderOptions black;
  black.coarse_samples = 12;
  black.fine_samples = 8;
  RenderOptions grey = black;
  grey.background = torch::tensor({0.25, 0.5, 1.0}, torch::kFloat32);  // the scene's colour, cast to the rays' type
  const RenderOutput a = RenderRays(f.network, f.sources, rays, black), b = RenderRays(f.network, f.sources, rays, grey);
  const torch::Tensor background = grey.background.to(torch::kFloat64);
  // A ray no source sees has no density: black without a background, exactly the background with one.
  EXPECT_EQ(a.fine.rgb.narrow(0, 0, 4).abs().max().item<double>(), 0);
  EXPECT_TRUE(torch::equal(b.fine.rgb.narrow(0, 0, 4), background.expand({4, 3})));
  EXPECT_TRUE(torch::equal(b.coarse.rgb.narrow(0, 0, 4), background.expand({4, 3})));
  // Elsewhere the background fills what the samples' weights leave: 1 - sum_n T_n alpha_n, the
  // weights summed here rather than the transmittance the renderer keeps.
  for (const auto& [plain, composited] : {std::pair{&a.coarse, &b.coarse}, std::pair{&a.fine, &b.fine}}) {
    const torch::Tensor left = 1 - plain->weights.sum(1, true);
    EXPECT_GT(left.narrow(0, 4, 20).max().item<double>(), 1e-3) << "the test needs rays that are partly transparent";
    EXPECT_LT((composited->rgb - (plain->rgb + left * background)).abs().max().item<double>(), 1e-12);
    EXPECT_TRUE(torch::equal(composited->opacity, plain->opacity));
  }
}

TEST(NetworkTest, OnlyARayNoSourceSeesTakesTheUnseenBackground) {
  Fixture f = Build(3, torch::kFloat64);
  const RayBatch rays = PartlyTransparentRays(f);
  RenderOptions black;
  black.coarse_samples = 12;
  black.fine_samples = 8;
  RenderOptions unseen = black;
  unseen.unseen_background = torch::tensor({0.25, 0.5, 1.0}, torch::kFloat32);
  const RenderOutput a = RenderRays(f.network, f.sources, rays, black), b = RenderRays(f.network, f.sources, rays, unseen);
  const torch::Tensor background = unseen.unseen_background.to(torch::kFloat64).expand({4, 3});
  for (const auto& [plain, with] : {std::pair{&a.coarse, &b.coarse}, std::pair{&a.fine, &b.fine}}) {
    EXPECT_TRUE(torch::equal(with->rgb.narrow(0, 0, 4), background));
    // The rays some source sees keep their colour, bit for bit, though they are partly transparent.
    EXPECT_GT((1 - plain->opacity.narrow(0, 4, 20)).max().item<double>(), 1e-3);
    EXPECT_TRUE(torch::equal(with->rgb.narrow(0, 4, 20), plain->rgb.narrow(0, 4, 20)));
  }
  // Where the weights composite a background, that one covers every ray and the other is not added.
  RenderOptions both = unseen;
  both.background = torch::tensor({0.0, 1.0, 0.0}, torch::kFloat32);
  RenderOptions composited = black;
  composited.background = both.background;
  EXPECT_TRUE(torch::equal(RenderRays(f.network, f.sources, rays, both).fine.rgb, RenderRays(f.network, f.sources, rays, composited).fine.rgb));
  // Which weights get which: compositing weights the scene's background everywhere, the others on unseen rays only.
  NetworkConfig config;
  const std::array<float, 3> white{1, 1, 1};
  EXPECT_FALSE(RenderBackground(config, white).defined());
  EXPECT_TRUE(torch::equal(UnseenRayBackground(config, white), torch::ones({3})));
  EXPECT_FALSE(UnseenRayBackground(config, std::nullopt).defined());
  RenderOptions set;
  SetRenderBackgrounds(config, white, &set);
  EXPECT_FALSE(set.background.defined());
  EXPECT_TRUE(torch::equal(set.unseen_background, torch::ones({3})));
  config.composite_background = true;
  EXPECT_TRUE(torch::equal(RenderBackground(config, white), torch::ones({3})));
  EXPECT_FALSE(UnseenRayBackground(config, white).defined());
}

TEST(NetworkTest, EarlyTerminationLeavesOutOnlySamplesPastTheCoarseSurface) {
  Fixture f = Build(3, torch::kFloat64);
  const RayBatch rays = TargetRays(32, 1, torch::kFloat64);
  torch::NoGradGuard no_grad;
  // A network whose density is large everywhere it is seen: the coarse transmittance drops below
  // the threshold within the first samples.
  f.network->density_mlp[6]->as<torch::nn::Linear>()->bias.fill_(8);
  RenderOptions options;
  options.coarse_samples = 16;
  options.fine_samples = 8;
  const RenderOutput full = RenderRays(f.network, f.sources, rays, options);
  options.termination = 1e-4;
  const RenderOutput cut = RenderRays(f.network, f.sources, rays, options);
  EXPECT_LE(cut.samples_per_ray, full.samples_per_ray);
  // What is left out had transmittance below 1e-4 in the coarse pass: the colours move, but little.
  const double moved = (full.fine.rgb - cut.fine.rgb).abs().max().item<double>();
  EXPECT_GT(moved, 0) << "no sample was left out";
  EXPECT_LT(moved, 0.05);
  EXPECT_TRUE(AllFinite(cut.fine.rgb) && AllFinite(cut.fine.depth));
  options.termination = 1e-300;  // never reached: identical to no termination
  const RenderOutput never = RenderRays(f.network, f.sources, rays, options);
  EXPECT_LT((full.fine.rgb - never.fine.rgb).abs().max().item<double>(), 1e-12);
}

TEST(NetworkTest, PermutingSourceViewsChangesNothing) {
  for (auto [class_token, pixel_colours] : {std::pair{true, false}, {false, false}, {true, true}}) {
    NetworkConfig config = TinyConfig();
    config.use_class_token = class_token;
    config.pixel_colours = pixel_colours;
    Fixture f = Build(4, torch::kFloat32, 1.0, config);
    const RayBatch rays = TargetRays(32, 1, torch::kFloat32);
    const torch::Tensor points = SamplePoints(rays, 10);
    const SampleOutput a = f.network->forward(f.sources, points, rays.directions);
    const SampleOutput b = f.network->forward(Subset(f.sources, torch::tensor({2, 0, 3, 1})), points, rays.directions);
    EXPECT_LT((a.sigma - b.sigma).abs().max().item<float>(), 1e-5) << "class token " << class_token << ", pixel colours " << pixel_colours;
    EXPECT_LT((a.rgb - b.rgb).abs().max().item<float>(), 1e-5) << "class token " << class_token << ", pixel colours " << pixel_colours;
    EXPECT_GT(a.view_count.min().item<float>(), 0) << "the test should see samples from several views";
  }
}

TEST(NetworkTest, AViewThatSeesNothingEqualsNoView) {
  for (bool pixel_colours : {false, true}) {
    SCOPED_TRACE(pixel_colours ? "pixel colours" : "features only");
    NetworkConfig config = TinyConfig();
    config.pixel_colours = pixel_colours;
    Fixture f = Build(3, torch::kFloat32, 1.0, config);
    // A fourth camera behind the others, looking away from the scene: it sees none of the samples.
    torch::Tensor r, t;
    LookAt(torch::tensor({0.0, 0.0, -8.0}), torch::tensor({0.0, 0.0, -20.0}), &r, &t);
    const torch::Tensor extra = torch::rand({1, 3, 32, 40});
    const SourceViews four =
        f.network->Encode(torch::cat({f.sources.images, extra}), torch::cat({f.sources.intrinsics, f.sources.intrinsics.narrow(0, 0, 1)}),
                          torch::cat({f.sources.rotation, r.unsqueeze(0)}), torch::cat({f.sources.translation, t.unsqueeze(0)}));
    const RayBatch rays = TargetRays(16, 1, torch::kFloat32);
    const torch::Tensor points = SamplePoints(rays, 10);
    const SampleOutput with = f.network->forward(four, points, rays.directions);
    const SampleOutput without = f.network->forward(f.sources, points, rays.directions);
    EXPECT_TRUE(torch::equal(with.view_count, without.view_count));
    EXPECT_LT((with.sigma - without.sigma).abs().max().item<float>(), 1e-5);
    EXPECT_LT((with.rgb - without.rgb).abs().max().item<float>(), 1e-5);
  }
}

TEST(NetworkTest, OnlyPixelColoursLetTheSourcesPixelsReachTheDensity) {
  // The same feature maps over other images: without pixel_colours the density reads the maps only
  // (the colours are blended, not looked at); with it the density sees the pixels too.
  for (bool pixel_colours : {false, true}) {
    NetworkConfig config = TinyConfig();
    config.pixel_colours = pixel_colours;
    Fixture f = Build(3, torch::kFloat64, 1.0, config);
    SourceViews other = f.sources;
    other.images = torch::rand_like(f.sources.images);
    const RayBatch rays = TargetRays(16, 1, torch::kFloat64);
    const torch::Tensor points = SamplePoints(rays, 10);
    const SampleOutput a = f.network->forward(f.sources, points, rays.directions);
    const SampleOutput b = f.network->forward(other, points, rays.directions);
    ASSERT_GT(a.view_count.max().item<double>(), 1);
    const double change = (a.sigma - b.sigma).abs().max().item<double>();
    if (pixel_colours) EXPECT_GT(change, 1e-6);
    else EXPECT_EQ(change, 0);
  }
}

TEST(NetworkTest, OnlyARayPositionCodeLetsTheDensityReadWhereItsSamplesLie) {
  // The same samples said to lie elsewhere on their rays: without the code the density cannot tell;
  // with it, it can. A network with the code refuses to run without the positions.
  for (int frequencies : {0, 4}) {
    NetworkConfig config = TinyConfig();
    config.ray_position_frequencies = frequencies;
    Fixture f = Build(3, torch::kFloat64, 1.0, config);
    const RayBatch rays = TargetRays(16, 1, torch::kFloat64);
    const torch::Tensor points = SamplePoints(rays, 10);
    const torch::Tensor here = SamplePositions(StratifiedDepths(rays.near, rays.far, 10, true), rays.near, rays.far, true);
    const SampleOutput a = f.network->forward(f.sources, points, rays.directions, here);
    const SampleOutput b = f.network->forward(f.sources, points, rays.directions, here.flip(1));
    ASSERT_GT(a.view_count.max().item<double>(), 1);
    const double change = (a.sigma - b.sigma).abs().max().item<double>();
    if (frequencies > 0) {
      EXPECT_GT(change, 1e-6);
      EXPECT_THROW(f.network->forward(f.sources, points, rays.directions), std::invalid_argument);
    } else {
      EXPECT_EQ(change, 0);
    }
  }
}

TEST(NetworkTest, AutogradMatchesFiniteDifferencesInDoublePrecision) {
  for (auto [pixel_colours, frequencies] : {std::pair{false, 0}, {true, 0}, {false, 3}}) {
    SCOPED_TRACE(pixel_colours ? "pixel colours" : frequencies ? "ray position code" : "features only");
    NetworkConfig config = TinyConfig();
    config.pixel_colours = pixel_colours;
    config.ray_position_frequencies = frequencies;
    Fixture f = Build(3, torch::kFloat64, 1.0, config);
    const RayBatch rays = TargetRays(6, 1, torch::kFloat64);
    const torch::Tensor points = SamplePoints(rays, 8);
    const torch::Tensor z = StratifiedDepths(rays.near, rays.far, 8, true);
    const torch::Tensor position = SamplePositions(z, rays.near, rays.far, true);
    torch::manual_seed(9);
    const torch::Tensor colour_weights = torch::rand({6, 3}, torch::kFloat64);
    auto loss = [&] {
      // Recompute the features too, so that the feature net's parameters are checked.
      const SourceViews s = f.network->Encode(f.sources.images, f.sources.intrinsics, f.sources.rotation, f.sources.translation);
      const SampleOutput out = f.network->forward(s, points, rays.directions, position);
      const CompositeOutput c = Composite(out.sigma, out.rgb, z);
      return (c.rgb * colour_weights).sum() + 0.1 * c.depth.sum();
    };
    f.network->zero_grad();
    loss().backward();
    int checked = 0;
    for (const auto& item : f.network->named_parameters()) {
      torch::Tensor p = item.value();
      torch::NoGradGuard no_grad;
      const torch::Tensor flat = p.view(-1), grad = p.grad().view(-1);
      for (int64_t k : {int64_t{0}, flat.numel() / 2, flat.numel() - 1}) {
        const double saved = flat[k].item<double>(), h = 1e-6;
        flat[k] = saved + h;
        const double up = loss().item<double>();
        flat[k] = saved - h;
        const double down = loss().item<double>();
        flat[k] = saved;
        const double numeric = (up - down) / (2 * h);
        EXPECT_NEAR(grad[k].item<double>(), numeric, 1e-6 + 1e-4 * std::abs(numeric)) << item.key() << "[" << k << "]";
        ++checked;
      }
    }
    EXPECT_GT(checked, 60);
  }
}

TEST(NetworkTest, HardCasesGiveFiniteOutputsAndGradients) {
  struct Case {
    const char* name;
    int views;
    double scale;
    bool identical;
    bool pixel_colours = false;
  };
  for (const Case& c : {Case{"2 views", 2, 1, false}, Case{"scale 1e-3", 3, 1e-3, false}, Case{"scale 1e3", 3, 1e3, false},
                        Case{"identical views", 3, 1, true}, Case{"identical views, pixel colours", 3, 1, true, true},
                        Case{"scale 1e-3, pixel colours", 3, 1e-3, false, true}}) {
    NetworkConfig config = TinyConfig();
    config.pixel_colours = c.pixel_colours;  // identical views: every colour spread is exactly zero
    Fixture f = Build(c.views, torch::kFloat32, c.scale, config);
    if (c.identical) f.sources = Subset(f.sources, torch::tensor({0, 0, 0}));
    RayBatch rays = TargetRays(24, c.scale, torch::kFloat32);
    // Some rays point away from every frustum, some samples lie behind the source cameras.
    rays.directions[0] = torch::tensor({0.0f, 0.0f, -1.0f});
    rays.directions[1] = torch::tensor({5.0f, 0.0f, 0.1f});
    rays.far[2] = 30 * c.scale;
    f.network->zero_grad();
    RenderOptions options;
    options.coarse_samples = 12;
    options.fine_samples = 6;
    const RenderOutput out = RenderRays(f.network, f.sources, rays, options);
    EXPECT_TRUE(AllFinite(out.fine.rgb) && AllFinite(out.fine.depth) && AllFinite(out.fine.weights)) << c.name;
    EXPECT_EQ(out.coarse.opacity[0].item<float>(), 0) << c.name << ": a ray no view sees has no density";
    RenderLoss(out, torch::rand({24, 3})).backward();
    for (const auto& p : f.network->parameters()) {
      if (p.grad().defined()) {
        EXPECT_TRUE(AllFinite(p.grad())) << c.name;
      }
    }
  }
}

TEST(NetworkTest, SamplesSeenByExactlyOneViewAreFinite) {
  Fixture f = Build(2);
  // Turn the second camera around (x and z axes flipped keeps a proper rotation): it sees nothing,
  // so every sample is seen by the first view alone and its variance over views is 0.
  torch::Tensor flip = torch::diag(torch::tensor({-1.0f, 1.0f, -1.0f}));
  f.sources.rotation[1] = torch::matmul(flip, f.sources.rotation[1]);
  f.sources.translation[1] = torch::matmul(flip, f.sources.translation[1]);
  f.sources.centres = -torch::matmul(f.sources.rotation.transpose(1, 2), f.sources.translation.unsqueeze(-1)).squeeze(-1);
  const RayBatch rays = TargetRays(16, 1, torch::kFloat32);
  f.network->zero_grad();
  const SampleOutput out = f.network->forward(f.sources, SamplePoints(rays, 10), rays.directions);
  EXPECT_EQ(out.view_count.max().item<float>(), 1);
  EXPECT_GT(out.view_count.sum().item<float>(), 0);
  EXPECT_TRUE(AllFinite(out.sigma) && AllFinite(out.rgb));
  (out.sigma.sum() + out.rgb.sum()).backward();
  for (const auto& p : f.network->parameters()) {
    if (p.grad().defined()) {
      EXPECT_TRUE(AllFinite(p.grad()));
    }
  }
}

TEST(NetworkTest, TheNetworkIsScaleInvariant) {
  // Only directions and projections enter the network, so scaling the whole scene changes nothing.
  Fixture unit = Build(3, torch::kFloat64, 1.0);
  for (double scale : {1e-3, 1e3}) {
    Fixture scaled = Build(3, torch::kFloat64, scale);
    const RayBatch a = TargetRays(16, 1.0, torch::kFloat64), b = TargetRays(16, scale, torch::kFloat64);
    const SampleOutput x = unit.network->forward(unit.sources, SamplePoints(a, 10), a.directions);
    const SampleOutput y = scaled.network->forward(scaled.sources, SamplePoints(b, 10), b.directions);
    EXPECT_LT((x.sigma - y.sigma).abs().max().item<double>(), 1e-9) << scale;
    EXPECT_LT((x.rgb - y.rgb).abs().max().item<double>(), 1e-9) << scale;
  }
}

TEST(NetworkTest, SinglePrecisionAgreesWithDoublePrecision) {
  Fixture f32 = Build(3, torch::kFloat32);
  Fixture f64 = Build(3, torch::kFloat64);
  const RayBatch a = TargetRays(32, 1, torch::kFloat32), b = TargetRays(32, 1, torch::kFloat64);
  RenderOptions options;
  options.coarse_samples = 16;
  options.fine_samples = 0;
  const RenderOutput x = RenderRays(f32.network, f32.sources, a, options);
  const RenderOutput y = RenderRays(f64.network, f64.sources, b, options);
  EXPECT_LT((x.coarse.rgb.to(torch::kFloat64) - y.coarse.rgb).abs().max().item<double>(), 1e-4);
  EXPECT_LT((x.coarse.opacity.to(torch::kFloat64) - y.coarse.opacity).abs().max().item<double>(), 1e-4);
}

// Rays through every pixel centre of a camera; direction z = 1 in camera axes, so z is depth.
RayBatch CameraRays(const torch::Tensor& k, const torch::Tensor& rotation, const torch::Tensor& translation, int width, int height,
                    double near, double far) {
  const auto options = k.options();
  const torch::Tensor v = torch::arange(height, options).view({height, 1}).expand({height, width}) + 0.5;
  const torch::Tensor u = torch::arange(width, options).view({1, width}).expand({height, width}) + 0.5;
  const torch::Tensor pixels = torch::stack({u, v, torch::ones_like(u)}, -1).view({-1, 3});  // [HW,3]
  const torch::Tensor in_cam = torch::matmul(pixels, torch::inverse(k).t());
  RayBatch rays;
  rays.directions = torch::matmul(in_cam, rotation);  // R^T applied to row vectors
  rays.origins = (-torch::matmul(rotation.t(), translation)).expand({width * height, 3}).contiguous();
  rays.near = torch::full({width * height}, near, options);
  rays.far = torch::full({width * height}, far, options);
  return rays;
}

// A smooth colour texture on the plane z = 0.
torch::Tensor PlaneColour(const RayBatch& rays) {
  const torch::Tensor s = -rays.origins.select(1, 2) / rays.directions.select(1, 2);
  const torch::Tensor p = rays.origins + s.unsqueeze(1) * rays.directions;
  const torch::Tensor x = p.select(1, 0), y = p.select(1, 1);
  return torch::stack({0.5 + 0.35 * torch::sin(2.5 * x + 1) * torch::cos(2 * y), 0.5 + 0.35 * torch::cos(3 * x - 2 * y),
                       0.5 + 0.3 * torch::sin(1.5 * x + 3 * y + 0.5)}, 1);
}

TEST(NetworkTest, OverfitsASmallSceneBeyondThirtyDecibels) {
  const int width = 40, height = 32;
  const TestCameras cams = ArcCameras(4, width, height, 1.0, torch::kFloat32, 30);
  // Views 0, 2, 3 are the sources; view 1 (inside the arc) is the target.
  std::vector<torch::Tensor> images;
  for (int i : {0, 2, 3}) {
    const RayBatch r = CameraRays(cams.intrinsics[i], cams.rotation[i], cams.translation[i], width, height, 2, 6);
    images.push_back(PlaneColour(r).view({height, width, 3}).permute({2, 0, 1}));
  }
  const torch::Tensor source_index = torch::tensor({0, 2, 3});
  const RayBatch target_rays = CameraRays(cams.intrinsics[1], cams.rotation[1], cams.translation[1], width, height, 2.5, 6);
  const torch::Tensor target = PlaneColour(target_rays);
  torch::manual_seed(1);
  Network network(TinyConfig());
  torch::optim::Adam adam(network->parameters(), torch::optim::AdamOptions(3e-3));
  RenderOptions options;
  options.coarse_samples = 16;
  options.fine_samples = 16;
  at::Generator generator = at::detail::createCPUGenerator(3);
  double psnr = 0;
  for (int step = 0; step < 600; ++step) {
    const SourceViews sources = network->Encode(torch::stack(images), cams.intrinsics.index_select(0, source_index),
                                                cams.rotation.index_select(0, source_index), cams.translation.index_select(0, source_index));
    options.generator = generator;
    // A random quarter of the target's rays per step.
    const torch::Tensor pick = torch::randperm(width * height, generator, torch::kLong).narrow(0, 0, width * height / 4);
    const RayBatch batch{target_rays.origins.index_select(0, pick), target_rays.directions.index_select(0, pick),
                         target_rays.near.index_select(0, pick), target_rays.far.index_select(0, pick), {}, {}, {}, {}, {}};
    const RenderOutput out = RenderRays(network, sources, batch, options);
    const torch::Tensor loss = RenderLoss(out, target.index_select(0, pick));
    adam.zero_grad();
    loss.backward();
    adam.step();
    if (step % 50 == 49) {
      torch::NoGradGuard no_grad;
      options.generator = c10::nullopt;
      const RenderOutput eval = RenderRays(network, sources, target_rays, options);
      psnr = -10 * std::log10(torch::mse_loss(eval.fine.rgb, target).item<double>());
      std::printf("step %d: %.2f dB\n", step + 1, psnr);
      if (psnr > 31) break;
    }
  }
  EXPECT_GT(psnr, 30);
}

}  // namespace
}  // namespace sparsenvs
