#pragma once
// Versioned single-file checkpoints (DESIGN §4): "SNVCKPT1", a little-endian uint64 header length,
// a JSON header (format version, network config, each tensor's name, dtype, shape and byte offset,
// free-form metadata), then the raw little-endian tensor data, 64-byte aligned. Unlike
// torch::save archives, this reads the same in any LibTorch version.
#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "model/network.h"

namespace sparsenvs {

constexpr int kCheckpointVersion = 1;

struct Checkpoint {
  NetworkConfig config;
  std::map<std::string, torch::Tensor> tensors;  // "model/<name>", "adam/<name>/exp_avg", "rng/..."
  nlohmann::json meta = nlohmann::json::object();  // step, training options, ...
};

nlohmann::json ConfigToJson(const NetworkConfig& config);
// Throws sparsenvs::Error naming `origin` for a missing or mistyped field.
NetworkConfig ConfigFromJson(const nlohmann::json& json, const std::string& origin);

void SaveCheckpoint(const Checkpoint& checkpoint, const std::filesystem::path& path);  // atomic
// Throws sparsenvs::Error naming the file for a wrong magic, version, truncated data or a header
// that does not describe the data.
Checkpoint LoadCheckpoint(const std::filesystem::path& path);

// The network's parameters and buffers under "model/".
void PutWeights(Network& network, Checkpoint* checkpoint);
// Copies "model/" tensors into a network built from checkpoint.config; every parameter must be
// present with its shape. Throws sparsenvs::Error naming `origin` otherwise.
void GetWeights(const Checkpoint& checkpoint, Network& network, const std::string& origin);
// Builds the network the checkpoint describes and loads its weights.
Network NetworkFromCheckpoint(const Checkpoint& checkpoint, const std::string& origin);

// The weighted mean of the "model/" tensors of checkpoints of one network (weight averaging: runs
// branched from the same weights and averaged often render better than any one of them). Every
// checkpoint must have the same config and the same model tensors (names, shapes, dtypes), except
// the fields that only say how the weights render (coarse_samples, fine_samples,
// composite_background): those are the first checkpoint's, and each one that differed is listed
// with its value in meta["config_kept_from_first"]. Floating tensors are summed, each times its
// weight, in double precision, divided by the sum of the weights and stored in their own dtype; any
// other tensor must be equal in all of them. `weights` (empty: all 1) must be >= 0 with a positive
// sum. The result holds weights only (no optimizer state, no step) and records its inputs, with
// their normalized weights, in meta["averaged_from"]. Throws sparsenvs::Error naming the file
// (`origins`) that differs.
Checkpoint AverageCheckpoints(const std::vector<Checkpoint>& checkpoints, const std::vector<std::string>& origins,
                              std::vector<double> weights = {});

// Where the weights come from, for logs: "step 20001", or "the mean of 6 checkpoints" for an average.
std::string WeightsProvenance(const Checkpoint& checkpoint);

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

// Adam's per-parameter state (step, exp_avg, exp_avg_sq) under "adam/", keyed by parameter name.
void PutAdamState(Network& network, torch::optim::Adam& adam, Checkpoint* checkpoint);
void GetAdamState(const Checkpoint& checkpoint, Network& network, torch::optim::Adam& adam);
// Whether the checkpoint holds any Adam state (a training checkpoint does; `grow` and `average` write weights only).
bool HasAdamState(const Checkpoint& checkpoint);

}  // namespace sparsenvs
