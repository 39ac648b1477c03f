#include "model/cost.h"

#include <cmath>

namespace sparsenvs {
namespace {

double ConvMacs(double out_pixels, int in, int out, int kernel) { return out_pixels * in * out * kernel * kernel; }

// A pre-norm Transformer layer over T tokens of width D with an FFN of width 2D.
double TransformerLayerMacs(double t, double d) { return t * (3 * d * d + d * d + 4 * d * d) + 2 * t * t * d; }

}  // namespace

std::vector<ComponentCost> CostPerRay(const NetworkConfig& c, int views, int width, int height) {
  const double v = views, d = c.feature_dim, dd = c.fusion_dim, h = c.density_hidden, hc = c.color_hidden;
  const double samples = c.coarse_samples + (c.fine_samples > 0 ? c.coarse_samples + c.fine_samples : 0);
  // Feature net at H/2, H/4, H/8, H/16 (ceil at each stride-2 step).
  const double p2 = std::ceil(width / 2.0) * std::ceil(height / 2.0);
  const double p4 = std::ceil(width / 4.0) * std::ceil(height / 4.0);
  const double p8 = std::ceil(width / 8.0) * std::ceil(height / 8.0);
  const double p16 = std::ceil(width / 16.0) * std::ceil(height / 16.0);
  auto residual = [](double pixels, int in, int out) { return ConvMacs(pixels, in, out, 3) + ConvMacs(pixels, out, out, 3) + ConvMacs(pixels, in, out, 1); };
  double feature = ConvMacs(p2, 3, c.enc_channels_1, 7) + residual(p4, c.enc_channels_1, c.enc_channels_2) +
                   residual(p8, c.enc_channels_2, c.enc_channels_3) + residual(p16, c.enc_channels_3, c.enc_channels_4) +
                   ConvMacs(p8, c.enc_channels_4 + c.enc_channels_3, c.enc_channels_3, 3) +
                   ConvMacs(p4, c.enc_channels_3 + c.enc_channels_2, c.enc_channels_2, 3) + ConvMacs(p4, c.enc_channels_2, c.feature_dim, 1);
  if (c.use_feature_transformer) feature += c.feature_transformer_layers * TransformerLayerMacs(p16, c.enc_channels_4);

  const double tokens = v + (c.use_class_token ? 1 : 0);
  const double pc = c.pixel_colours ? 1 : 0;  // pixel_colours: a view's colour less the mean (3), the mean and spread (6)
  const double fusion_in = v * d * dd + 2 * d * dd + pc * (v * 3 * dd + 6 * dd);
  const double fusion = c.fusion == "vit" ? c.fusion_layers * TransformerLayerMacs(tokens, dd) : tokens * 4 * dd * dd + 2 * tokens * tokens * dd;
  // Ray attention over a pass of n samples: per sample its position code's map (2F inputs to D, with
  // ray_position_frequencies), its projections and its row of scores over the ray's samples.
  auto ray_pass = [&](double n) { return n * (2.0 * c.ray_position_frequencies * dd + 4 * dd * dd + 2 * n * dd); };
  const double ray = ray_pass(c.coarse_samples) + (c.fine_samples > 0 ? ray_pass(c.coarse_samples + c.fine_samples) : 0);
  const double density = dd * h + 2 * h * h + h;
  const double colour = v * (d * hc + 4 * hc + hc * hc + hc) + 2 * d * hc + pc * (v * 3 * hc + 6 * hc);
  return {{"feature_net", 2 * feature, "image"},
          {"view_fusion_input", 2 * samples * fusion_in, "ray"},
          {"view_fusion", 2 * samples * fusion, "ray"},
          {"ray_attention", 2 * ray, "ray"},
          {"density_mlp", 2 * samples * density, "ray"},
          {"colour_head", 2 * samples * colour, "ray"}};
}

}  // namespace sparsenvs
