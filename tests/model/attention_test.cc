// The self-attention and Transformer layer: the first-row shortcut the view fusion takes against
// the full computation, values and gradients, in fp64.
#include "model/attention.h"

#include <gtest/gtest.h>

namespace sparsenvs {
namespace {

TEST(AttentionTest, FirstRowOfAttentionAndTransformerLayerEqualsTheFullComputation) {
  torch::manual_seed(3);
  SelfAttention attention(16, 4);
  TransformerLayer layer(16, 4, 32);
  attention->to(torch::kFloat64);
  layer->to(torch::kFloat64);
  const torch::Tensor x = torch::randn({50, 5, 16}, torch::kFloat64).requires_grad_();
  torch::Tensor ignore = torch::rand({50, 5}) < 0.4;
  ignore.select(1, 0).fill_(false);  // every row keeps a key
  for (bool masked : {false, true}) {
    const torch::Tensor mask = masked ? ignore : torch::Tensor();
    const torch::Tensor full_a = attention(x, mask).select(1, 0), first_a = attention->forward_first(x, mask);
    const torch::Tensor full_t = layer(x, mask).select(1, 0), first_t = layer->forward_first(x, mask);
    EXPECT_LT((full_a - first_a).abs().max().item<double>(), 1e-12);
    EXPECT_LT((full_t - first_t).abs().max().item<double>(), 1e-12);
    const torch::Tensor w = torch::randn({50, 16}, torch::kFloat64);
    const torch::Tensor g_full = torch::autograd::grad({(full_t * w).sum()}, {x})[0];
    const torch::Tensor g_first = torch::autograd::grad({(first_t * w).sum()}, {x})[0];
    EXPECT_LT((g_full - g_first).abs().max().item<double>(), 1e-12);
  }
}

}  // namespace
}  // namespace sparsenvs
