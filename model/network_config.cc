#include "model/network_config.h"

#include <stdexcept>
#include <utility>

namespace sparsenvs {

void NetworkConfig::Check() const {
  auto positive = [](int v, const char* name) {
    if (v <= 0) throw std::invalid_argument(std::string("network config: ") + name + " must be positive");
  };
  for (auto [v, name] : {std::pair{enc_channels_1, "enc_channels_1"}, {enc_channels_2, "enc_channels_2"}, {enc_channels_3, "enc_channels_3"},
                         {enc_channels_4, "enc_channels_4"}, {feature_dim, "feature_dim"}, {fusion_dim, "fusion_dim"},
                         {fusion_heads, "fusion_heads"}, {ray_heads, "ray_heads"}, {density_hidden, "density_hidden"},
                         {color_hidden, "color_hidden"}, {coarse_samples, "coarse_samples"}, {feature_transformer_heads, "feature_transformer_heads"}})
    positive(v, name);
  if (fine_samples < 0 || fusion_layers < 0 || feature_transformer_layers < 0)
    throw std::invalid_argument("network config: fine_samples and layer counts must be >= 0");
  if (enc_channels_4 % 4 || enc_channels_4 % feature_transformer_heads)
    throw std::invalid_argument("network config: enc_channels_4 must be divisible by 4 and by feature_transformer_heads");
  if (fusion_dim % fusion_heads || fusion_dim % ray_heads)
    throw std::invalid_argument("network config: fusion_dim must be divisible by fusion_heads and ray_heads");
  if (fusion != "vit" && fusion != "mha") throw std::invalid_argument("network config: fusion must be \"vit\" or \"mha\"");
  if (ray_position_frequencies < 0 || ray_position_frequencies > 16)
    throw std::invalid_argument("network config: ray_position_frequencies must be in 0..16");
}

}  // namespace sparsenvs
