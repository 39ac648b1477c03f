#pragma once
// Shared by the pipeline tests that run stages end to end: a network small enough that fine-tuning
// and rendering take seconds, and random weights for it saved as a checkpoint.
#include <torch/torch.h>

#include <string>

#include "model/network.h"
#include "pipeline/render/checkpoint.h"

namespace sparsenvs::testing {

inline NetworkConfig TinyStageConfig() {
  NetworkConfig c;
  c.enc_channels_1 = 8, c.enc_channels_2 = 8, c.enc_channels_3 = 8, c.enc_channels_4 = 16;
  c.feature_transformer_layers = 1, c.feature_transformer_heads = 2, c.feature_dim = 8;
  c.fusion_dim = 8, c.fusion_layers = 1, c.fusion_heads = 2, c.ray_heads = 2;
  c.density_hidden = 8, c.color_hidden = 8, c.coarse_samples = 6, c.fine_samples = 4;
  return c;
}

// Seeded random weights of TinyStageConfig() at `path`; returns the path.
inline std::string SaveTinyCheckpoint(const std::string& path) {
  torch::manual_seed(0);
  Network network(TinyStageConfig());
  Checkpoint c;
  c.config = TinyStageConfig();
  PutWeights(network, &c);
  SaveCheckpoint(c, path);
  return path;
}

}  // namespace sparsenvs::testing
