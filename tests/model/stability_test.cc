// Numerical stability on hard cases (label `stability`): each case renders in fp32 with gradients
// and in fp64 with the same weights, and asserts finite colours, depths and gradients and a bounded
// difference from the fp64 reference.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "tests/model/network_fixtures.h"

namespace sparsenvs {
namespace {
using namespace fixtures;

struct Case {
  std::string name;
  std::vector<double> angles_deg = {-20, 0, 20};  // source cameras on a circle of radius 4 around the origin
  double baseline = 0;                            // > 0: cameras side by side this far apart instead
  double scale = 1;                               // the whole scene (cameras, near, far) scaled
  std::string images = "random";                  // random | black | white | saturated | identical
  double near = 2.5, far = 6.0;
  std::string rays = "between";                   // between | behind (all samples behind the sources) | miss
  bool inverse_depth = true;                      // sample placement (false: linear in depth)
};

struct Result {
  torch::Tensor rgb, depth, opacity;  // fp64 copies
  bool gradients_finite = true;
  int gradients_checked = 0;
};

Result Render(const Case& c, torch::Dtype dtype) {
  torch::manual_seed(5);
  Network network(TinyConfig());
  {
    // A random network's density saturates every ray; lower it so that opacities fall between 0
    // and 1 and the comparison covers partial transmittance.
    torch::NoGradGuard no_grad;
    network->density_mlp[6]->as<torch::nn::Linear>()->bias.fill_(-4);
  }
  network->to(dtype);
  const auto options = torch::TensorOptions().dtype(dtype);
  const int v = c.baseline > 0 ? 3 : static_cast<int>(c.angles_deg.size());
  std::vector<torch::Tensor> ks, rs, ts;
  for (int i = 0; i < v; ++i) {
    torch::Tensor centre;
    if (c.baseline > 0) {
      centre = torch::tensor({c.baseline * i, 0.0, -4.0}, options);
    } else {
      const double a = c.angles_deg[i] * M_PI / 180;
      centre = torch::tensor({4 * std::sin(a), 0.0, -4 * std::cos(a)}, options);
    }
    torch::Tensor r, t;
    LookAt(centre * c.scale, torch::zeros({3}, options), &r, &t);
    ks.push_back(torch::tensor({{48.0, 0.0, 20.0}, {0.0, 48.0, 16.0}, {0.0, 0.0, 1.0}}, options));
    rs.push_back(r);
    ts.push_back(t);
  }
  torch::manual_seed(6);
  torch::Tensor images = torch::rand({v, 3, 32, 40});
  if (c.images == "black") images.zero_();
  if (c.images == "white") images.fill_(1);
  if (c.images == "saturated") images = (images > 0.5).to(torch::kFloat32);
  if (c.images == "identical") images = images.narrow(0, 0, 1).expand({v, 3, 32, 40}).contiguous();
  const SourceViews s = network->Encode(images.to(dtype), torch::stack(ks), torch::stack(rs), torch::stack(ts));

  RayBatch rays = TargetRays(24, c.scale, dtype);
  rays.near.fill_(c.near * c.scale);
  rays.far.fill_(c.far * c.scale);
  if (c.rays == "behind") rays.directions.select(1, 2).mul_(-1);                           // away from the scene, behind every source
  if (c.rays == "miss") rays.directions = torch::tensor({1.0, 0.0, 0.05}, options).expand({24, 3}).contiguous();  // beside every frustum
  RenderOptions render;
  render.coarse_samples = 12;
  render.fine_samples = 6;
  render.inverse_depth = c.inverse_depth;
  const RenderOutput out = RenderRays(network, s, rays, render);
  torch::manual_seed(7);
  (out.fine.rgb * torch::rand({24, 3}).to(dtype)).sum().add(out.fine.depth.sum() / c.scale).add(out.coarse.rgb.sum()).backward();
  Result result;
  for (const auto& p : network->parameters()) {
    if (!p.grad().defined()) continue;
    result.gradients_finite = result.gradients_finite && torch::isfinite(p.grad()).all().item<bool>();
    ++result.gradients_checked;
  }
  result.rgb = out.fine.rgb.detach().to(torch::kFloat64);
  result.depth = out.fine.depth.detach().to(torch::kFloat64) / c.scale;
  result.opacity = out.fine.opacity.detach().to(torch::kFloat64);
  return result;
}

class StabilityTest : public ::testing::TestWithParam<Case> {};

TEST_P(StabilityTest, FiniteAndCloseToDoublePrecision) {
  const Case& c = GetParam();
  const Result single = Render(c, torch::kFloat32), reference = Render(c, torch::kFloat64);
  for (const Result* r : {&single, &reference}) {
    EXPECT_TRUE(AllFinite(r->rgb)) << c.name;
    EXPECT_TRUE(AllFinite(r->depth)) << c.name;
    EXPECT_TRUE(AllFinite(r->opacity)) << c.name;
    EXPECT_TRUE(r->gradients_finite) << c.name;
    EXPECT_GT(r->gradients_checked, 10) << c.name;
    EXPECT_GE(r->rgb.min().item<double>(), 0) << c.name;
    EXPECT_LE(r->opacity.max().item<double>(), 1 + 1e-6) << c.name;
  }
  const double rgb_error = (single.rgb - reference.rgb).abs().max().item<double>();
  std::printf("%-30s max |rgb32 - rgb64| %.2e, opacity in [%.3f, %.3f]\n", c.name.c_str(), rgb_error, reference.opacity.min().item<double>(),
              reference.opacity.max().item<double>());
  EXPECT_LT(rgb_error, 2e-3) << c.name;
  EXPECT_LT((single.opacity - reference.opacity).abs().max().item<double>(), 2e-3) << c.name;
  // Depth where there is something to have a depth, relative to the scene's far bound.
  const torch::Tensor solid = reference.opacity > 1e-2;
  if (solid.any().item<bool>()) {
    EXPECT_LT(((single.depth - reference.depth).abs() / c.far).index({solid}).max().item<double>(), 2e-3) << c.name;
  }
  if (c.rays == "behind" || c.rays == "miss") {
    EXPECT_EQ(reference.opacity.max().item<double>(), 0) << c.name << ": no source sees these samples, so they hold nothing";
  }
}

std::vector<Case> Cases() {
  std::vector<Case> cases;
  auto add = [&](Case c) { cases.push_back(c); };
  add({"three_views"});
  add({"two_views", {-20, 20}});
  add({"two_views_180_degrees_apart", {-90, 90}});
  Case tiny{"baseline_1e-6_of_depth"};
  tiny.baseline = 4e-6;
  add(tiny);
  for (double scale : {1e-3, 1e3}) {
    Case scaled{scale < 1 ? "scene_scaled_1e-3" : "scene_scaled_1e3"};
    scaled.scale = scale;
    add(scaled);
  }
  Case behind{"samples_behind_the_cameras"};
  behind.rays = "behind";
  add(behind);
  Case miss{"rays_that_miss_every_frustum"};
  miss.rays = "miss";
  add(miss);
  for (const char* images : {"black", "white", "saturated", "identical"}) {
    Case c{std::string("images_") + images};
    c.images = images;
    add(c);
  }
  Case near{"near_plane_1e-6"};  // disparity 1e6: every sample crowds the target camera, which no source sees
  near.near = 1e-6;
  add(near);
  Case near_linear{"near_plane_1e-6_linear_in_depth"};
  near_linear.near = 1e-6;
  near_linear.inverse_depth = false;
  add(near_linear);
  return cases;
}

INSTANTIATE_TEST_SUITE_P(HardCases, StabilityTest, ::testing::ValuesIn(Cases()),
                         [](const ::testing::TestParamInfo<Case>& param) {
                           std::string name = param.param.name;
                           for (char& ch : name)
                             if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
                           return name;
                         });

}  // namespace
}  // namespace sparsenvs
