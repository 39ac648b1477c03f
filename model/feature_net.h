#pragma once
// The feature net M (docs/design.md §4): a residual conv encoder to H/16, 2-D sin-cos positional encoding,
// Transformer layers over the H/16 tokens, and a decoder with bilinear x2 upsampling and skip
// connections back to H/4.
#include <torch/torch.h>

#include "model/attention.h"
#include "model/network_config.h"

namespace sparsenvs {

struct ResidualBlockImpl : torch::nn::Module {
  ResidualBlockImpl(int in, int out, int stride);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, shortcut{nullptr};
};
TORCH_MODULE(ResidualBlock);

// [H*W, dim] sin-cos encoding of the (row, column) grid: dim/4 frequencies per axis.
torch::Tensor PositionalEncoding2d(int64_t height, int64_t width, int64_t dim, const torch::TensorOptions& options);

struct FeatureNetImpl : torch::nn::Module {
  explicit FeatureNetImpl(const NetworkConfig& config);
  // images: [V,3,H,W] in [0,1] -> features [V,d,ceil(H/4),ceil(W/4)]
  torch::Tensor forward(const torch::Tensor& images);

  NetworkConfig config;
  torch::nn::Conv2d stem{nullptr};
  ResidualBlock down1{nullptr}, down2{nullptr}, down3{nullptr};
  torch::nn::ModuleList transformer{nullptr};
  torch::nn::Conv2d up1{nullptr}, up2{nullptr}, head{nullptr};
};
TORCH_MODULE(FeatureNet);

}  // namespace sparsenvs
