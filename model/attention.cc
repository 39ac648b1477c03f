#include "model/attention.h"

#include <cmath>
#include <limits>

namespace sparsenvs {

SelfAttentionImpl::SelfAttentionImpl(int dim, int heads_) : heads(heads_) {
  TORCH_CHECK(dim % heads == 0, "attention dim ", dim, " is not divisible by ", heads, " heads");
  qkv = register_module("qkv", torch::nn::Linear(dim, 3 * dim));
  out = register_module("out", torch::nn::Linear(dim, dim));
}

torch::Tensor SelfAttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& ignore) {
  const int64_t b = x.size(0), t = x.size(1), d = x.size(2), dh = d / heads;
  // [B,T,3,H,dh] -> three [B,H,T,dh]
  const torch::Tensor qkv_all = qkv(x).view({b, t, 3, heads, dh}).permute({2, 0, 3, 1, 4});
  const torch::Tensor q = qkv_all[0], k = qkv_all[1], v = qkv_all[2];
  torch::Tensor scores = torch::matmul(q, k.transpose(-2, -1)) / std::sqrt(static_cast<double>(dh));  // [B,H,T,T]
  if (ignore.defined()) scores = scores.masked_fill(ignore.view({b, 1, 1, t}), -std::numeric_limits<double>::infinity());
  const torch::Tensor attended = torch::matmul(torch::softmax(scores, -1), v);                         // [B,H,T,dh]
  return out(attended.transpose(1, 2).reshape({b, t, d}));
}

TransformerLayerImpl::TransformerLayerImpl(int dim, int heads, int ffn_dim) {
  norm1 = register_module("norm1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim})));
  norm2 = register_module("norm2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim})));
  attention = register_module("attention", SelfAttention(dim, heads));
  ffn1 = register_module("ffn1", torch::nn::Linear(dim, ffn_dim));
  ffn2 = register_module("ffn2", torch::nn::Linear(ffn_dim, dim));
}

torch::Tensor TransformerLayerImpl::forward(const torch::Tensor& x, const torch::Tensor& ignore) {
  const torch::Tensor y = x + attention(norm1(x), ignore);
  return y + ffn2(torch::gelu(ffn1(norm2(y))));
}

}  // namespace sparsenvs
