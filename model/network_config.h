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
  // Trained with what a ray leaves transparent taking its scene's background colour (Blender
  // scenes: white; RenderOptions::background); false: black, as every checkpoint before the field.
  bool composite_background = false;
  // The view tokens and the colour head also read each source's own pixel colour at the sample
  // (bilinear, at the sources' resolution): how far it is from the mean over the views that see the
  // sample, and that mean and the colours' spread: photo-consistency at the pixels' scale, which the
  // H/4 feature maps blur. Their weights are columns appended to fusion_in and color_in, so
  // `grow --pixel-colours` adds them as zeros.
  bool pixel_colours = false;
  // Inputs pixel_colours appends to fusion_in and color_in: the view's colour less the mean (3), then
  // the mean and the standard deviation over the views (6).
  int PixelColourInputs() const { return pixel_colours ? 9 : 0; }
  // The ray attention also reads where each sample lies on its ray: its position t in [0,1] between
  // the ray's near and far bounds in the coordinate the coarse samples are spaced evenly in (inverse
  // depth for forward-facing scenes, depth for 360 degree ones), as sin / cos of 2^k pi t for k below
  // this count, added to the tokens through a linear map. 0: none (attention over a ray's samples is
  // then blind to their order and spacing). t is free of the scene's scale. `grow
  // --ray-position-frequencies` adds the map with zero weights.
  int ray_position_frequencies = 0;

  // Throws std::invalid_argument naming the field for inconsistent values.
  void Check() const;
};

// Calls f(name, field) for every field, so that JSON, command-line flags and printing share one list.
template <typename Config, typename F>
void ForEachConfigField(Config& c, F&& f) {
  f("enc_channels_1", c.enc_channels_1), f("enc_channels_2", c.enc_channels_2), f("enc_channels_3", c.enc_channels_3),
      f("enc_channels_4", c.enc_channels_4), f("feature_transformer_layers", c.feature_transformer_layers),
      f("feature_transformer_heads", c.feature_transformer_heads), f("feature_dim", c.feature_dim), f("fusion_dim", c.fusion_dim),
      f("fusion_layers", c.fusion_layers), f("fusion_heads", c.fusion_heads), f("ray_heads", c.ray_heads),
      f("density_hidden", c.density_hidden), f("color_hidden", c.color_hidden), f("coarse_samples", c.coarse_samples),
      f("fine_samples", c.fine_samples), f("use_feature_transformer", c.use_feature_transformer),
      f("use_class_token", c.use_class_token), f("fusion", c.fusion), f("composite_background", c.composite_background),
      f("pixel_colours", c.pixel_colours), f("ray_position_frequencies", c.ray_position_frequencies);
}

// Fields added after checkpoints were shipped: a config without one means the default, which is
// what those checkpoints were trained with. Every other field must be present.
inline bool ConfigFieldMayBeAbsent(const std::string& name) {
  return name == "composite_background" || name == "pixel_colours" || name == "ray_position_frequencies";
}

}  // namespace sparsenvs
