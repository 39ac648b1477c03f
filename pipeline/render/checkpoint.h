#pragma once
// Versioned single-file checkpoints (docs/design.md §4; the layout in checkpoint_file.h) as
// tensors. Unlike torch::save archives, this reads the same in any LibTorch version.
#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "model/network.h"
#include "pipeline/render/checkpoint_file.h"

namespace sparsenvs {

struct Checkpoint {
  NetworkConfig config;
  std::map<std::string, torch::Tensor> tensors;  // "model/<name>", "adam/<name>/exp_avg", "rng/..."
  nlohmann::json meta = nlohmann::json::object();  // step, training options, ...
  std::string origin;  // the file LoadCheckpoint read it from, for errors (MetaValue)
};

// MetaValue (checkpoint_file.h) of a checkpoint's meta, naming its file.
template <typename T>
T MetaValue(const Checkpoint& checkpoint, const std::string& key, T fallback) {
  return MetaValue(checkpoint.meta, key, std::move(fallback), checkpoint.origin);
}

void SaveCheckpoint(const Checkpoint& checkpoint, const std::filesystem::path& path);  // atomic
// Throws sparsenvs::Error naming the file for a wrong magic, version, truncated data or a header
// that does not describe the data (ReadCheckpointLayout).
Checkpoint LoadCheckpoint(const std::filesystem::path& path);

// The network's parameters and buffers under "model/".
void PutWeights(Network& network, Checkpoint* checkpoint);
// Copies "model/" tensors into a network built from checkpoint.config; every parameter must be
// present with its shape. Throws sparsenvs::Error naming `origin` otherwise.
void GetWeights(const Checkpoint& checkpoint, Network& network, const std::string& origin);
// Builds the network the checkpoint describes and loads its weights.
Network NetworkFromCheckpoint(const Checkpoint& checkpoint, const std::string& origin);

// WeightsProvenance and PriorLegs (checkpoint_file.h) of a checkpoint's meta.
inline std::string WeightsProvenance(const Checkpoint& checkpoint) { return WeightsProvenance(checkpoint.meta); }
inline nlohmann::json PriorLegs(const Checkpoint& init, const std::string& path) { return PriorLegs(init.meta, path); }

// Adam's per-parameter state (step, exp_avg, exp_avg_sq) under "adam/", keyed by parameter name.
void PutAdamState(Network& network, torch::optim::Adam& adam, Checkpoint* checkpoint);
void GetAdamState(const Checkpoint& checkpoint, Network& network, torch::optim::Adam& adam);
// Whether the checkpoint holds any Adam state (a training checkpoint does; `grow` and `average` write weights only).
bool HasAdamState(const Checkpoint& checkpoint);

}  // namespace sparsenvs
