#include "model/feature_net.h"

#include <cmath>

namespace sparsenvs {
namespace F = torch::nn::functional;
namespace {

torch::nn::Conv2d Conv(int in, int out, int kernel, int stride = 1) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, kernel).stride(stride).padding(kernel / 2));
}

torch::Tensor UpsampleTo(const torch::Tensor& x, const torch::Tensor& like) {
  return F::interpolate(x, F::InterpolateFuncOptions()
                               .size(std::vector<int64_t>{like.size(2), like.size(3)})
                               .mode(torch::kBilinear)
                               .align_corners(false));
}

}  // namespace

ResidualBlockImpl::ResidualBlockImpl(int in, int out, int stride) {
  conv1 = register_module("conv1", Conv(in, out, 3, stride));
  conv2 = register_module("conv2", Conv(out, out, 3));
  shortcut = register_module("shortcut", Conv(in, out, 1, stride));
}

torch::Tensor ResidualBlockImpl::forward(const torch::Tensor& x) {
  return torch::relu(conv2(torch::relu(conv1(x))) + shortcut(x));
}

torch::Tensor PositionalEncoding2d(int64_t height, int64_t width, int64_t dim, const torch::TensorOptions& options) {
  TORCH_CHECK(dim % 4 == 0, "positional encoding needs a dimension divisible by 4, got ", dim);
  const int64_t n = dim / 4;
  const torch::Tensor frequencies = torch::exp(torch::arange(n, options) * (-std::log(10000.0) / n));  // [n]
  const torch::Tensor rows = torch::arange(height, options).view({height, 1, 1}) * frequencies;          // [H,1,n]
  const torch::Tensor cols = torch::arange(width, options).view({1, width, 1}) * frequencies;            // [1,W,n]
  const torch::Tensor pe = torch::cat({torch::sin(rows).expand({height, width, n}), torch::cos(rows).expand({height, width, n}),
                                       torch::sin(cols).expand({height, width, n}), torch::cos(cols).expand({height, width, n})},
                                      -1);
  return pe.reshape({height * width, dim});
}

FeatureNetImpl::FeatureNetImpl(const NetworkConfig& c) : config(c) {
  stem = register_module("stem", Conv(3, c.enc_channels_1, 7, 2));                               // H/2
  down1 = register_module("down1", ResidualBlock(c.enc_channels_1, c.enc_channels_2, 2));         // H/4
  down2 = register_module("down2", ResidualBlock(c.enc_channels_2, c.enc_channels_3, 2));         // H/8
  down3 = register_module("down3", ResidualBlock(c.enc_channels_3, c.enc_channels_4, 2));         // H/16
  transformer = register_module("transformer", torch::nn::ModuleList());
  if (c.use_feature_transformer)
    for (int i = 0; i < c.feature_transformer_layers; ++i)
      transformer->push_back(TransformerLayer(c.enc_channels_4, c.feature_transformer_heads, 2 * c.enc_channels_4));
  up1 = register_module("up1", Conv(c.enc_channels_4 + c.enc_channels_3, c.enc_channels_3, 3));  // H/8
  up2 = register_module("up2", Conv(c.enc_channels_3 + c.enc_channels_2, c.enc_channels_2, 3));  // H/4
  head = register_module("head", Conv(c.enc_channels_2, c.feature_dim, 1));
}

torch::Tensor FeatureNetImpl::forward(const torch::Tensor& images) {
  const torch::Tensor x2 = torch::relu(stem(images * 2 - 1));
  const torch::Tensor x4 = down1(x2);
  const torch::Tensor x8 = down2(x4);
  torch::Tensor x16 = down3(x8);
  if (!transformer->is_empty()) {
    const int64_t v = x16.size(0), c = x16.size(1), h = x16.size(2), w = x16.size(3);
    torch::Tensor tokens = x16.flatten(2).transpose(1, 2) + PositionalEncoding2d(h, w, c, x16.options());  // [V,hw,C]
    for (const auto& layer : *transformer) tokens = layer->as<TransformerLayer>()->forward(tokens);
    x16 = tokens.transpose(1, 2).reshape({v, c, h, w});
  }
  const torch::Tensor y8 = torch::relu(up1(torch::cat({UpsampleTo(x16, x8), x8}, 1)));
  const torch::Tensor y4 = torch::relu(up2(torch::cat({UpsampleTo(y8, x4), x4}, 1)));
  return head(y4);
}

}  // namespace sparsenvs
