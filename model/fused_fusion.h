#pragma once
// The view fusion at inference (eq. 3 and the ViT over the views with a class token) as one CPU
// kernel. LibTorch runs it as a chain of [samples x views, 32]-shaped products, layer norms and
// elementwise operations, each a pass over memory; the kernel takes 16 samples at a time through
// every step of every layer while they stay in the cache, in products written for 32-wide tokens.
// The same weights and the same arithmetic in float: it agrees with the LibTorch path to float
// rounding (tests/model/fused_fusion_test.cc). Only for inference: it has no backward pass.
#include <torch/torch.h>

#include <vector>

namespace sparsenvs {

// The fused token width the kernel is written for (NetworkConfig::fusion_dim of every shipped
// checkpoint); other widths run on LibTorch.
inline constexpr int64_t kFusedFusionDim = 32;

// Instruction sets the kernel is compiled for. The best one this CPU runs is used; tests run each.
enum class FusionIsa { kBaseline, kAvx2, kAvx512 };
bool CpuRunsIsa(FusionIsa isa);
FusionIsa BestFusionIsa();

// One pre-norm Transformer layer (TransformerLayer in model/attention.h); products as torch's
// Linear stores them, [out, in].
struct FusionLayerWeights {
  torch::Tensor norm1_weight, norm1_bias, qkv_weight, qkv_bias, out_weight, out_bias;
  torch::Tensor norm2_weight, norm2_bias, ffn1_weight, ffn1_bias, ffn2_weight, ffn2_bias;
  double norm1_eps = 1e-5, norm2_eps = 1e-5;
};

struct FusionWeights {
  torch::Tensor in_view;    // [D,d]  eq. (3)'s weights on a view's feature
  torch::Tensor in_sample;  // [D,2d] on the mean and variance over the views
  torch::Tensor in_bias;    // [D]
  torch::Tensor in_colour, in_colour_stats;  // [D,3], [D,6] with NetworkConfig::pixel_colours, else undefined
  torch::Tensor class_token;                 // [D]
  std::vector<FusionLayerWeights> layers;    // at least one; the last gives the class token's row only
  int heads = 0;
};

// What the views give M samples (NetworkImpl's view statistics), float, CPU.
struct FusionInputs {
  torch::Tensor f_rows;        // [M*V,d]
  torch::Tensor mean_var;      // [M,2d]
  torch::Tensor colour_rows;   // [M*V,3], with in_colour
  torch::Tensor colour_stats;  // [M,6], with in_colour_stats
  torch::Tensor ignore_views;  // [M,V] bool: the view does not see the sample
};

// The fused class token of each sample after the last layer, [M,D]; 0 where no view sees the sample.
torch::Tensor FusedViewFusion(const FusionWeights& weights, const FusionInputs& inputs, FusionIsa isa = BestFusionIsa());

// GELU, 0.5 x (1 + erf(x / sqrt 2)), as the kernel computes it (erf from a polynomial and an
// exponential, absolute error ~1e-7), in place on n values: for tests.
void KernelGelu(float* x, int64_t n, FusionIsa isa);

// While it lives, the calling thread's view fusion runs in this kernel where it applies (float,
// no gradient recorded, D = 32, a class token, ViT layers). Per thread, as autocast is: each tile
// worker sets its own (RenderRays does, from RenderOptions::fused_fusion).
class FusedFusionScope {
 public:
  explicit FusedFusionScope(bool on);
  ~FusedFusionScope();
  FusedFusionScope(const FusedFusionScope&) = delete;
  FusedFusionScope& operator=(const FusedFusionScope&) = delete;

 private:
  bool was_ = false;
};
bool FusedFusionEnabled();

}  // namespace sparsenvs
