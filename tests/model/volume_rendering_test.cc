#include "model/volume_rendering.h"

#include <gtest/gtest.h>

#include <cmath>

namespace sparsenvs {
namespace {

torch::TensorOptions F64() { return torch::TensorOptions().dtype(torch::kFloat64); }

TEST(CompositeTest, ConstantDensityGivesTheClosedFormOpacity) {
  const int n = 16;
  const double s = 0.07;
  const auto sigma = torch::full({3, n}, s, F64());
  const auto rgb = torch::rand({3, n, 3}, F64());
  const auto z = torch::linspace(1, 2, n, F64()).expand({3, n});
  const CompositeOutput out = Composite(sigma, rgb, z);
  for (int r = 0; r < 3; ++r) {
    EXPECT_NEAR(out.opacity[r].item<double>(), 1 - std::exp(-n * s), 1e-14);
    // w_n = exp(-n s) (1 - exp(-s)): a geometric sequence.
    for (int k = 0; k < n; ++k) EXPECT_NEAR(out.weights[r][k].item<double>(), std::exp(-k * s) * (1 - std::exp(-s)), 1e-15);
  }
}

TEST(CompositeTest, AnOpaqueSampleReturnsItsColourAndDepth) {
  auto sigma = torch::zeros({1, 5}, F64());
  sigma[0][2] = 1e4;  // alpha = 1 to double precision
  sigma[0][4] = 1e4;  // hidden behind it
  const auto rgb = torch::rand({1, 5, 3}, F64());
  const auto z = torch::arange(5, F64()).unsqueeze(0) + 1;
  const CompositeOutput out = Composite(sigma, rgb, z);
  EXPECT_TRUE(torch::allclose(out.rgb[0], rgb[0][2], 0, 1e-12));
  EXPECT_NEAR(out.depth[0].item<double>(), 3, 1e-12);
  EXPECT_NEAR(out.opacity[0].item<double>(), 1, 1e-12);
  EXPECT_EQ(out.weights[0][4].item<double>(), 0);
}

TEST(CompositeTest, MatchesANaiveProductOfTransmittances) {
  torch::manual_seed(3);
  const auto sigma = torch::rand({4, 9}, F64()) * 2;
  const auto rgb = torch::rand({4, 9, 3}, F64());
  const auto z = torch::rand({4, 9}, F64()).cumsum(1);
  const CompositeOutput out = Composite(sigma, rgb, z);
  for (int r = 0; r < 4; ++r) {
    double transmittance = 1, opacity = 0, red = 0;
    for (int k = 0; k < 9; ++k) {
      const double alpha = 1 - std::exp(-sigma[r][k].item<double>());
      const double w = transmittance * alpha;
      opacity += w;
      red += w * rgb[r][k][0].item<double>();
      transmittance *= 1 - alpha;
    }
    EXPECT_NEAR(out.opacity[r].item<double>(), opacity, 1e-13);
    EXPECT_NEAR(out.rgb[r][0].item<double>(), red, 1e-13);
    EXPECT_NEAR(out.weights[r].sum().item<double>(), out.opacity[r].item<double>(), 1e-14);
  }
}

TEST(CompositeTest, GradientsStayFiniteForHugeAndZeroDensities) {
  auto sigma = torch::tensor({{0.0, 0.0, 1e6, 1e6}}, F64()).requires_grad_(true);
  const auto rgb = torch::rand({1, 4, 3}, F64()).requires_grad_(true);
  const auto z = torch::tensor({{1.0, 2.0, 3.0, 4.0}}, F64());
  const CompositeOutput out = Composite(sigma, rgb, z);
  (out.rgb.sum() + out.depth.sum()).backward();
  EXPECT_TRUE(torch::isfinite(sigma.grad()).all().item<bool>());
  EXPECT_TRUE(torch::isfinite(rgb.grad()).all().item<bool>());
  // Empty rays (no density anywhere): zero opacity, finite depth.
  const CompositeOutput empty = Composite(torch::zeros({2, 3}, F64()), torch::rand({2, 3, 3}, F64()), torch::ones({2, 3}, F64()));
  EXPECT_TRUE(torch::isfinite(empty.depth).all().item<bool>());
  EXPECT_EQ(empty.opacity.sum().item<double>(), 0);
}

}  // namespace
}  // namespace sparsenvs
