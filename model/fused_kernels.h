#pragma once
// The network's per-sample work at inference as fused CPU kernels: the view fusion (eq. 3 and the
// ViT over the views with a class token), the colour head (eqs. 6-7) and the density (eqs. 4-5:
// attention along the ray, its layer norm and the density MLP). LibTorch runs each as a chain of [samples, 32]-shaped products,
// layer norms and elementwise operations, each a pass over memory; the kernels take a few samples
// (a ray) at a time through every step while they stay in the cache, in products written for
// 32-wide tokens. The same weights and the same arithmetic in float: they agree with the LibTorch
// path to float rounding (tests/model/fused_kernels_test.cc). Inference only: no backward pass.
#include <torch/torch.h>

#include <vector>

#include "model/isa.h"  // FusionIsa

namespace sparsenvs {

// The fused token width the kernel is written for (NetworkConfig::fusion_dim of every shipped
// checkpoint); other widths run on LibTorch.
inline constexpr int64_t kFusedFusionDim = 32;
// The most source views the kernels take; a sample with more runs on LibTorch.
inline constexpr int64_t kFusedMaxViews = 15;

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

// eqs. (6-7), the colour head: each view's blend weight from MLP_c([f || mean || var || delta_d
// (|| colour terms)]), a softmax over the views that see the sample, the blend of their colours.
struct ColourWeights {
  torch::Tensor in_view, in_sample, in_bias, in_delta;  // [H,d], [H,2d], [H], [H,4]: color_in's columns
  torch::Tensor in_colour, in_colour_stats;             // [H,3], [H,6] with pixel colours, else undefined
  torch::Tensor mid_weight, mid_bias, out_weight, out_bias;  // [H,H], [H], [1,H], [1]
};
// The colour head's hidden widths the kernel is written for (NetworkConfig::color_hidden).
bool FusedColourHiddenFits(int64_t hidden);
// inputs as for FusedViewFusion, colours [M,V,3] each view's colour at the sample, points and
// directions [M,3] (the samples and their rays' directions), centres [V,3] -> rgb [M,3], 0 where
// no view sees the sample.
torch::Tensor FusedColourBlend(const ColourWeights& weights, const FusionInputs& inputs, const torch::Tensor& colours, const torch::Tensor& points,
                               const torch::Tensor& directions, const torch::Tensor& centres, FusionIsa isa = BestFusionIsa());

// The density MLP's hidden widths the kernel is written for (NetworkConfig::density_hidden).
bool FusedDensityHiddenFits(int64_t hidden);

struct DensityWeights {
  torch::Tensor qkv_weight, qkv_bias, out_weight, out_bias;  // the ray attention (SelfAttention), [out, in]
  int heads = 0;
  torch::Tensor norm_weight, norm_bias;                      // its post-norm
  double norm_eps = 1e-5;
  std::vector<torch::Tensor> mlp_weights, mlp_biases;        // D -> h, h -> h, ..., h -> 1, ReLU between
};

// eqs. (4-5) for R rays of N samples: tokens [R,N,D] (the fused tokens, with the position code
// added where the network has one), seen [R,N] bool -> sigma [R,N] = softplus(MLP(LN(x + Attn(x)))),
// 0 where unseen. A ray's attention skips its unseen samples; a ray none of whose samples any view
// sees attends to all of them (its sigma is 0 anyway).
torch::Tensor FusedDensity(const DensityWeights& weights, const torch::Tensor& tokens, const torch::Tensor& seen,
                           FusionIsa isa = BestFusionIsa());

// GELU, 0.5 x (1 + erf(x / sqrt 2)), as the kernel computes it (erf from a polynomial and an
// exponential, absolute error ~1e-7), in place on n values: for tests.
void KernelGelu(float* x, int64_t n, FusionIsa isa);

// While it lives, the calling thread's view fusion, colour head and density run in these kernels
// where they apply (float, no gradient recorded, no autocast, D = 32; the fusion with a class token
// and ViT layers). Per thread, as autocast is: each tile worker sets its own (RenderRays does, from
// RenderOptions::fused_kernels).
class FusedKernelScope {
 public:
  explicit FusedKernelScope(bool on);
  ~FusedKernelScope();
  FusedKernelScope(const FusedKernelScope&) = delete;
  FusedKernelScope& operator=(const FusedKernelScope&) = delete;

 private:
  bool was_ = false;
};
bool FusedKernelsEnabled();

}  // namespace sparsenvs
