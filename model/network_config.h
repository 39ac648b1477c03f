#pragma once
// Every size and switch of the network, saved with the weights in each checkpoint.
#include <string>

namespace sparsenvs {

struct NetworkConfig {
  // Feature net M: encoder channels at H/2, H/4, H/8, H/16; Transformer at H/16; output at H/4.
  int enc_channels_1 = 16, enc_channels_2 = 32, enc_channels_3 = 48, enc_channels_4 = 64;
  int feature_transformer_layers = 2;
  int feature_transformer_heads = 4;  // d_model = enc_channels_4
  int feature_dim = 32;               // d: channels of F_v at H/4
  // View fusion (ViT over views) and ray attention.
  int fusion_dim = 32;                // D
  int fusion_layers = 2;              // p
  int fusion_heads = 4;
  int ray_heads = 4;
  int density_hidden = 64;            // MLP_d width (4 layers)
  int color_hidden = 32;              // MLP_c width
  // Samples per ray.
  int coarse_samples = 48;
  int fine_samples = 48;
  // Paper ablations.
  bool use_feature_transformer = true;  // false: no Transformer in the feature net
  bool use_class_token = true;          // false: the nearest view's token is the fused token
  std::string fusion = "vit";           // "vit" or "mha" (one plain multi-head attention layer)

  // Throws std::invalid_argument naming the field for inconsistent values.
  void Check() const;
};

}  // namespace sparsenvs
