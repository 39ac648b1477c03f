// Depth samples along rays: stratified, importance-sampled from a piecewise constant pdf, and
// their positions between near and far.
#include "model/sampling.h"

#include <gtest/gtest.h>

namespace sparsenvs {
namespace {

TEST(SamplingTest, ImportanceSamplesFollowAPiecewiseConstantPdf) {
  const torch::Tensor bins = torch::tensor({{0.0, 1.0, 2.0, 3.0, 5.0}}, torch::kFloat64);
  const torch::Tensor weights = torch::tensor({{0.1, 0.4, 0.0, 0.5}}, torch::kFloat64);
  at::Generator generator = at::detail::createCPUGenerator(42);
  const torch::Tensor samples = SamplePdf(bins, weights, 200000, generator);
  const double expected[4] = {0.1, 0.4, 0.0, 0.5};
  for (int k = 0; k < 4; ++k) {
    const double fraction = ((samples >= bins[0][k]) & (samples < bins[0][k + 1])).to(torch::kFloat64).mean().item<double>();
    EXPECT_NEAR(fraction, expected[k], 0.005) << "bin " << k;
  }
  // Uniform within a bin: the last bin [3, 5) has its mean at 4.
  const torch::Tensor last = samples.masked_select(samples >= 3);
  EXPECT_NEAR(last.mean().item<double>(), 4.0, 0.01);
  // Deterministic quantiles: 10 samples, the first in bin 0 and five in the last bin.
  const torch::Tensor q = SamplePdf(bins, weights, 10);
  EXPECT_LT(q[0][0].item<double>(), 1.0);
  EXPECT_EQ((q >= 3).sum().item<int64_t>(), 5);
  EXPECT_TRUE((q.narrow(1, 1, 9) >= q.narrow(1, 0, 9)).all().item<bool>());
}

TEST(SamplingTest, StratifiedDepthsAreLinearInDepthOrDisparity) {
  const torch::Tensor near = torch::tensor({1.0}, torch::kFloat64), far = torch::tensor({4.0}, torch::kFloat64);
  const torch::Tensor linear = StratifiedDepths(near, far, 3, false);
  EXPECT_NEAR(linear[0][0].item<double>(), 1.5, 1e-12);  // bin midpoints of [1,4] in thirds
  EXPECT_NEAR(linear[0][2].item<double>(), 3.5, 1e-12);
  const torch::Tensor inverse = StratifiedDepths(near, far, 3, true);
  EXPECT_NEAR(1 / inverse[0][1].item<double>(), 0.5 * (1.0 + 0.25), 1e-12);  // disparity midpoint
  at::Generator generator = at::detail::createCPUGenerator(1);
  const torch::Tensor jittered = StratifiedDepths(near.expand({1000}), far.expand({1000}), 3, false, generator);
  EXPECT_TRUE(((jittered.select(1, 0) >= 1) & (jittered.select(1, 0) < 2)).all().item<bool>());
}

TEST(SamplingTest, SamplePositionsPutStratifiedSamplesAtTheirBinsFractions) {
  // Jittered samples of bin i with offset u lie at (i + u) / N in either coordinate, whatever the
  // scene's scale; the ends are 0 and 1, and a depth past them is clamped.
  for (bool inverse : {false, true}) {
    for (double scale : {1e-3, 1.0, 1e3}) {
      const torch::Tensor near = torch::tensor({1.0, 2.0}, torch::kFloat64) * scale, far = torch::tensor({4.0, 100.0}, torch::kFloat64) * scale;
      const torch::Tensor u = torch::tensor({{0.0, 0.25, 0.5, 0.9}, {0.5, 0.1, 0.7, 0.3}}, torch::kFloat64);
      const torch::Tensor z = StratifiedDepths(near, far, 4, inverse, c10::nullopt, u);
      const torch::Tensor expected = (torch::arange(4, torch::kFloat64).unsqueeze(0) + u) / 4.0;
      EXPECT_LT((SamplePositions(z, near, far, inverse) - expected).abs().max().item<double>(), 1e-12) << inverse << " " << scale;
      const torch::Tensor ends = torch::stack({near, far, far * 2}, 1);
      EXPECT_TRUE(torch::allclose(SamplePositions(ends, near, far, inverse), torch::tensor({{0.0, 1.0, 1.0}, {0.0, 1.0, 1.0}}, torch::kFloat64)));
    }
  }
}

}  // namespace
}  // namespace sparsenvs
