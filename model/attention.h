#pragma once
// Multi-head self-attention with a key mask, and the pre-norm Transformer layer built from it.
// Written out (rather than torch::nn::TransformerEncoderLayer) because LibTorch 1.13's C++ layer has
// no pre-norm variant and because the 4-token attention over views is the hot loop (docs/design.md §6).
#include <torch/torch.h>

namespace sparsenvs {

struct SelfAttentionImpl : torch::nn::Module {
  // Up to this many tokens per item, attention runs in SmallAttention's fused kernel rather than
  // as batched matmuls.
  static constexpr int64_t kFusedTokens = 128;
  SelfAttentionImpl(int dim, int heads);
  // x: [B,T,D], ignore: [B,T] bool (true: this key is not attended to) or undefined -> [B,T,D].
  // Every row must keep at least one key.
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& ignore = {});
  // forward(x, ignore).select(1, 0) without computing the other rows: x [B,T,D] -> [B,D].
  torch::Tensor forward_first(const torch::Tensor& x, const torch::Tensor& ignore = {});
  int heads;
  torch::nn::Linear qkv{nullptr}, out{nullptr};
};
TORCH_MODULE(SelfAttention);

struct TransformerLayerImpl : torch::nn::Module {
  TransformerLayerImpl(int dim, int heads, int ffn_dim);
  // Pre-norm: x + Attn(LN(x)), then + FFN(LN(x)). x: [B,T,D] -> [B,T,D].
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& ignore = {});
  // forward(x, ignore).select(1, 0) without computing the other rows: x [B,T,D] -> [B,D].
  torch::Tensor forward_first(const torch::Tensor& x, const torch::Tensor& ignore = {});
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  SelfAttention attention{nullptr};
  torch::nn::Linear ffn1{nullptr}, ffn2{nullptr};
};
TORCH_MODULE(TransformerLayer);

}  // namespace sparsenvs
