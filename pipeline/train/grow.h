#pragma once
// `sparsenvs grow`: a larger network that computes exactly what trained weights compute.
#include <string>

#include "pipeline/render/checkpoint.h"

namespace sparsenvs {

// The sizes a trained network can grow by without changing what it computes.
struct Growth {
  int density_hidden = 0;  // wider density MLP (0: keep)
  int color_hidden = 0;    // wider colour MLP (0: keep)
  int fusion_layers = 0;   // more view-fusion Transformer layers, appended (0: keep)
  // Wider feature-net encoder at H/2, H/4, H/8 (0: keep). The H/16 width stays: it is the d_model
  // of the feature Transformer, whose LayerNorms would see the new channels.
  int enc_channels_1 = 0, enc_channels_2 = 0, enc_channels_3 = 0;
  bool pixel_colours = false;  // add NetworkConfig::pixel_colours' inputs (false: keep)
  int ray_position_frequencies = 0;  // add the ray attention's position code of this size (0: keep)
};
// The checkpoint's configuration with `growth` applied. Throws sparsenvs::Error naming `origin` for a
// size below the checkpoint's, extra layers on an "mha" fusion or a position code other than the
// checkpoint's own.
NetworkConfig GrownConfig(const NetworkConfig& from, const Growth& growth, const std::string& origin);
// A network of config `to` (GrownConfig of the checkpoint's) that computes what the checkpoint's
// network computes: every trained weight is copied into its grown tensor (the leading block; a layer
// reading concatenated maps gets each part's old channels at that part's new offset); new hidden
// units and channels keep their fresh incoming weights and get zero outgoing ones, and each appended
// pre-norm layer gets zero output projections, so that it starts as the identity, and an added ray
// position code a zero map. Training then
// moves the new weights away from zero (their gradients are not zero).
Network GrowNetwork(const Checkpoint& checkpoint, const NetworkConfig& to, const std::string& origin);

// The grown network as a checkpoint of weights only (no optimizer state), recording where it came
// from (meta "grown_from" = `origin`, "grown_from_step"). New units' incoming weights are drawn
// from LibTorch's generator, seeded here (0) so that the same input grows the same file.
Checkpoint GrowCheckpoint(const Checkpoint& from, const Growth& growth, const std::string& origin);

struct GrowOptions {
  std::string checkpoint, out;
  Growth growth;
  void Check() const;  // sizes >= 0 (0: keep)
};

// `sparsenvs grow`: reads options.checkpoint, writes the grown checkpoint to options.out.
Checkpoint GrowFile(const GrowOptions& options);

}  // namespace sparsenvs
