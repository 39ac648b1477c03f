#pragma once
// Scaled dot-product attention over the tokens of many small items (the source views of one
// sample; the samples of one ray), as a fused CPU kernel with its own backward pass. For such
// shapes a batched matmul spends nearly all its time on per-matrix overhead (docs/design.md §6); this
// computes each item's T x T scores in a loop instead, in parallel over items.
#include <torch/torch.h>

namespace sparsenvs {

// q, k, v: [B,T,H,dh] (float or double, CPU; bf16 is computed in float and returned as float);
// ignore: [B,T] bool (true: key not attended to) or undefined; every item must keep at least one
// key. -> [B,T,H,dh]. Differentiable in q, k, v.
torch::Tensor SmallAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& ignore);

}  // namespace sparsenvs
