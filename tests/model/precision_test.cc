// bf16 matrix products at inference (model/precision.h): they agree with the float render within
// what bf16's 8-bit significand allows, are used only where the CPU has them, never while
// gradients are recorded, and leave the thread's autocast state as it was.
#include "model/precision.h"

#include <ATen/autocast_mode.h>
#include <gtest/gtest.h>

#include "tests/model/network_fixtures.h"

namespace sparsenvs {
namespace {
using fixtures::Build;
using fixtures::TargetRays;

RenderOutput Render(fixtures::Fixture& f, const RayBatch& rays, bool bf16) {
  RenderOptions options;
  options.coarse_samples = 16;
  options.fine_samples = 16;
  options.bf16 = bf16;
  return RenderRays(f.network, f.sources, rays, options);
}

double MaxDifference(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

TEST(PrecisionTest, Bf16ProductsAgreeWithFloatWhereTheCpuHasThem) {
  fixtures::Fixture f = Build(3);
  const RayBatch rays = TargetRays(256, 1, torch::kFloat32);
  torch::NoGradGuard no_grad;
  const RenderOutput exact = Render(f, rays, false), fast = Render(f, rays, true);
  ASSERT_EQ(fast.fine.rgb.scalar_type(), torch::kFloat);
  ASSERT_EQ(fast.fine.depth.scalar_type(), torch::kFloat);
  const double colour = MaxDifference(exact.fine.rgb, fast.fine.rgb), opacity = MaxDifference(exact.fine.opacity, fast.fine.opacity);
  const double depth = MaxDifference(exact.fine.depth, fast.fine.depth) / (rays.far - rays.near).max().item<double>();
  if (!CpuHasBf16Products()) {
    // The float fallback: the same render.
    EXPECT_EQ(colour, 0);
    EXPECT_EQ(depth, 0);
    GTEST_SKIP() << "this CPU has no AVX-512 BF16: bf16 products fall back to float (checked equal)";
  }
  // Each product's inputs are rounded to 8 significant bits (relative error 2^-9). The geometry
  // barely moves (measured here: opacity 2e-7, depth 2e-5 of the interval); the colours, a softmax
  // over the sources whose logits carry that error, move by 0.008 on average and up to 0.05 (the
  // tolerance stated in docs/benchmarks.md, where bf16 cost fern 0.38 dB).
  EXPECT_GT(colour, 0) << "the bf16 path did not run";
  EXPECT_LT(colour, 0.1);
  EXPECT_LT((exact.fine.rgb - fast.fine.rgb).abs().mean().item<double>(), 3.0 / 255);
  EXPECT_LT(opacity, 1e-3);
  EXPECT_LT(depth, 1e-3);  // as a share of the sampled interval
}

TEST(PrecisionTest, GradientsAreRecordedInFloat) {
  fixtures::Fixture f = Build(3);
  const RayBatch rays = TargetRays(32, 1, torch::kFloat32);
  const RenderOutput exact = Render(f, rays, false), asked = Render(f, rays, true);
  EXPECT_EQ(MaxDifference(exact.fine.rgb, asked.fine.rgb), 0);
}

TEST(PrecisionTest, TheGuardRestoresTheThreadsAutocastState) {
  ASSERT_FALSE(at::autocast::is_cpu_enabled());
  {
    const Bf16Products on(true);
    EXPECT_TRUE(at::autocast::is_cpu_enabled());
    EXPECT_EQ(at::autocast::get_autocast_cpu_dtype(), at::kBFloat16);
    {
      const Bf16Products off(false);
      EXPECT_TRUE(at::autocast::is_cpu_enabled());
    }
  }
  EXPECT_FALSE(at::autocast::is_cpu_enabled());
}

}  // namespace
}  // namespace sparsenvs
