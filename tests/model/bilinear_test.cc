#include "model/bilinear.h"

#include <gtest/gtest.h>

#include <cmath>

namespace sparsenvs {
namespace {

// The lookup every sample makes into every source's feature map and image: our kernel against
// bilinear interpolation of a function it must reproduce exactly, and against grid_sample.
TEST(BilinearLookupTest, ReproducesALinearFunctionAndAgreesWithGridSampleInEitherLayout) {
  torch::manual_seed(11);
  const int64_t views = 2, channels = 3, h = 6, w = 8, m = 500;
  const double width = 16, height = 12;  // the maps at half the image's resolution
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  // Map value at map pixel (x, y) of channel c: (c + 1)(x + 10 y) + c + 100 v.
  const torch::Tensor x = torch::arange(w, f64).view({1, 1, 1, w}), y = torch::arange(h, f64).view({1, 1, h, 1});
  const torch::Tensor c = torch::arange(channels, f64).view({1, channels, 1, 1}), v = torch::arange(views, f64).view({views, 1, 1, 1});
  const torch::Tensor linear = ((c + 1) * (x + 10 * y) + c + 100 * v).contiguous();
  // Pixels whose map position lies between map pixel centres: x = u w / width - 0.5 in [0, w - 1].
  const torch::Tensor u_in = 1 + torch::rand({views, m}, f64) * (width - 2), v_in = 1 + torch::rand({views, m}, f64) * (height - 2);
  const torch::Tensor inside = torch::stack({u_in, v_in}, -1);
  const torch::Tensor valid = torch::rand({views, m}) < 0.8;
  torch::NoGradGuard no_grad;
  for (const torch::Tensor& maps : {linear, ChannelsLastForLookup(linear)}) {
    const torch::Tensor got = BilinearLookup(maps, inside, valid, width, height);  // [M,V,C]
    ASSERT_EQ(got.sizes(), (std::vector<int64_t>{m, views, channels}));
    const torch::Tensor mx = (u_in * (w / width) - 0.5).t().unsqueeze(-1), my = (v_in * (h / height) - 0.5).t().unsqueeze(-1);
    const torch::Tensor cc = torch::arange(channels, f64).view({1, 1, channels}), vv = torch::arange(views, f64).view({1, views, 1});
    const torch::Tensor expected = ((cc + 1) * (mx + 10 * my) + cc + 100 * vv) * valid.t().unsqueeze(-1).to(torch::kFloat64);
    EXPECT_LT((got - expected).abs().max().item<double>(), 1e-12);
  }
  // Random maps and pixels reaching past the edges (zero padding there), against grid_sample.
  const torch::Tensor maps = torch::randn({views, channels, h, w}, f64);
  const torch::Tensor pixels = torch::stack({torch::rand({views, m}, f64) * (width + 4) - 2, torch::rand({views, m}, f64) * (height + 4) - 2}, -1);
  torch::Tensor grid = torch::stack({pixels.select(2, 0) * (2 / width) - 1, pixels.select(2, 1) * (2 / height) - 1}, -1).unsqueeze(1);
  namespace F = torch::nn::functional;
  const torch::Tensor reference =
      F::grid_sample(maps, grid, F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false))
          .squeeze(2)
          .permute({2, 0, 1}) *
      valid.t().unsqueeze(-1).to(torch::kFloat64);
  for (const torch::Tensor& layout : {maps, ChannelsLastForLookup(maps)}) {
    EXPECT_LT((BilinearLookup(layout, pixels, valid, width, height) - reference).abs().max().item<double>(), 1e-12);
    const torch::Tensor single = BilinearLookup(layout.to(torch::kFloat32), pixels.to(torch::kFloat32), valid, width, height);
    EXPECT_LT((single.to(torch::kFloat64) - reference).abs().max().item<double>(), 1e-5);
  }
}

TEST(BilinearLookupTest, MapsThatLearnGetTheirGradient) {
  torch::manual_seed(12);
  const torch::Tensor maps = torch::randn({2, 4, 5, 6}, torch::kFloat64).requires_grad_();
  const torch::Tensor pixels = torch::rand({2, 40, 2}, torch::kFloat64) * 10;
  const torch::Tensor valid = torch::ones({2, 40}, torch::kBool);
  const torch::Tensor weights = torch::randn({40, 2, 4}, torch::kFloat64);
  const torch::Tensor grad = torch::autograd::grad({(BilinearLookup(maps, pixels, valid, 12, 10) * weights).sum()}, {maps})[0];
  // The lookup is linear in the maps: its gradient, applied to the maps, gives back the loss.
  torch::NoGradGuard no_grad;
  EXPECT_NEAR((grad * maps).sum().item<double>(), (BilinearLookup(maps, pixels, valid, 12, 10) * weights).sum().item<double>(), 1e-10);
  EXPECT_GT(grad.abs().sum().item<double>(), 0);
}

}  // namespace
}  // namespace sparsenvs
