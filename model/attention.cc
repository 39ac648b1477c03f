#include "model/attention.h"

#include "model/small_attention.h"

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
  // [B,T,3D] -> three [B,T,H,dh]. chunk (not select) so that the backward pass concatenates the
  // three gradients instead of scattering each into a zero tensor of the full size.
  const std::vector<torch::Tensor> parts = qkv(x).chunk(3, -1);
  const torch::Tensor q = parts[0].reshape({b, t, heads, dh}), k = parts[1].reshape({b, t, heads, dh}),
                      v = parts[2].reshape({b, t, heads, dh});
  const double scale = 1.0 / std::sqrt(static_cast<double>(dh));
  const torch::Tensor minus_infinity = torch::full({}, -std::numeric_limits<double>::infinity(), x.options());
  torch::Tensor attended;
  if (t <= kFusedTokens) {
    attended = SmallAttention(q, k, v, ignore);
  } else {
    const torch::Tensor qh = q.transpose(1, 2), kh = k.transpose(1, 2), vh = v.transpose(1, 2);  // [B,H,T,dh]
    torch::Tensor scores = torch::matmul(qh, kh.transpose(-2, -1)) * scale;                       // [B,H,T,T]
    if (ignore.defined()) scores = torch::where(ignore.view({b, 1, 1, t}), minus_infinity, scores);
    attended = torch::matmul(torch::softmax(scores, -1), vh).transpose(1, 2);                    // [B,T,H,dh]
  }
  return out(attended.reshape({b, t, d}));
}

torch::Tensor SelfAttentionImpl::forward_first(const torch::Tensor& x, const torch::Tensor& ignore) {
  const int64_t b = x.size(0), t = x.size(1), d = x.size(2), dh = d / heads;
  const torch::Tensor w = qkv->weight, bias = qkv->bias;
  const torch::Tensor q = torch::nn::functional::linear(x.select(1, 0), w.narrow(0, 0, d), bias.narrow(0, 0, d)).view({b, 1, heads, dh});
  const std::vector<torch::Tensor> kv = torch::nn::functional::linear(x, w.narrow(0, d, 2 * d), bias.narrow(0, d, 2 * d)).chunk(2, -1);
  const torch::Tensor k = kv[0].reshape({b, t, heads, dh}), v = kv[1].reshape({b, t, heads, dh});
  // One query per item: the scores are an elementwise product summed over dh, [B,T,H].
  torch::Tensor scores = (q * k).sum(-1) * (1.0 / std::sqrt(static_cast<double>(dh)));
  if (ignore.defined()) {
    scores = torch::where(ignore.unsqueeze(-1), torch::full({}, -std::numeric_limits<double>::infinity(), x.options()), scores);
  }
  const torch::Tensor attended = (torch::softmax(scores, 1).unsqueeze(-1) * v).sum(1);  // [B,H,dh]
  return out(attended.reshape({b, d}));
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

torch::Tensor TransformerLayerImpl::forward_first(const torch::Tensor& x, const torch::Tensor& ignore) {
  const torch::Tensor y = x.select(1, 0) + attention->forward_first(norm1(x), ignore);
  return y + ffn2(torch::gelu(ffn1(norm2(y))));
}

}  // namespace sparsenvs
