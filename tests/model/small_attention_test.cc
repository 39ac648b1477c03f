// The fused attention kernel for a few tokens against the textbook formula in fp64.
#include "model/small_attention.h"

#include <gtest/gtest.h>

#include <cmath>

namespace sparsenvs {
namespace {

TEST(SmallAttentionTest, MatchesTheTextbookFormulaAndItsGradients) {
  for (int64_t t : {1, 4, 33}) {
    torch::manual_seed(t);
    const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
    const int64_t b = 7, h = 2, dh = 3;
    const torch::Tensor q = torch::randn({b, t, h, dh}, f64).requires_grad_(true);
    const torch::Tensor k = torch::randn({b, t, h, dh}, f64).requires_grad_(true);
    const torch::Tensor v = torch::randn({b, t, h, dh}, f64).requires_grad_(true);
    torch::Tensor ignore = torch::rand({b, t}) < 0.3;
    ignore.select(1, 0).fill_(false);  // every item keeps a key
    const torch::Tensor weights = torch::randn({b, t, h, dh}, f64);
    // Reference: softmax(Q K^T / sqrt(dh) masked) V per item and head, with matmuls.
    torch::Tensor scores = torch::matmul(q.transpose(1, 2), k.transpose(1, 2).transpose(-2, -1)) / std::sqrt(3.0);  // [B,H,T,T]
    scores = scores.masked_fill(ignore.view({b, 1, 1, t}), -INFINITY);
    const torch::Tensor reference = torch::matmul(torch::softmax(scores, -1), v.transpose(1, 2)).transpose(1, 2);
    const auto reference_grads = torch::autograd::grad({(reference * weights).sum()}, {q, k, v});
    const torch::Tensor fused = SmallAttention(q, k, v, ignore);
    const auto fused_grads = torch::autograd::grad({(fused * weights).sum()}, {q, k, v});
    EXPECT_LT((fused - reference).abs().max().item<double>(), 1e-12) << t;
    for (int i = 0; i < 3; ++i) EXPECT_LT((fused_grads[i] - reference_grads[i]).abs().max().item<double>(), 1e-12) << t << " grad " << i;
    // A masked key gets no gradient.
    EXPECT_EQ(fused_grads[1].masked_select(ignore.view({b, t, 1, 1}).expand({b, t, h, dh})).abs().sum().item<double>(), 0);
  }
}

}  // namespace
}  // namespace sparsenvs
