#pragma once
// Versioned single-file checkpoints (docs/design.md §4): "SNVCKPT1", a little-endian uint64 header length,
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

// Where the weights come from, for logs: "step 20001", "step 6000; 64981 steps over 6 training
// runs and 1 average" where the file records the runs its --init weights came from (meta "legs",
// which `train` writes), or "the mean of 6 checkpoints" for an average.
std::string WeightsProvenance(const Checkpoint& checkpoint);
// The runs behind --init weights read from `path`, for the meta of a run trained on from them: their
// own "legs", then one for them ({"weights": file name, "steps": N}, or "averaged_from" / "grown_from_step").
nlohmann::json PriorLegs(const Checkpoint& init, const std::string& path);

// Adam's per-parameter state (step, exp_avg, exp_avg_sq) under "adam/", keyed by parameter name.
void PutAdamState(Network& network, torch::optim::Adam& adam, Checkpoint* checkpoint);
void GetAdamState(const Checkpoint& checkpoint, Network& network, torch::optim::Adam& adam);
// Whether the checkpoint holds any Adam state (a training checkpoint does; `grow` and `average` write weights only).
bool HasAdamState(const Checkpoint& checkpoint);

}  // namespace sparsenvs
