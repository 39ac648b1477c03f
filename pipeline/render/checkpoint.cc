#include "pipeline/render/checkpoint.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "io/atomic_file.h"
#include "io/check.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;
namespace {

constexpr char kMagic[8] = {'S', 'N', 'V', 'C', 'K', 'P', 'T', '1'};

std::string DtypeName(torch::Dtype dtype) {
  switch (dtype) {
    case torch::kFloat32: return "float32";
    case torch::kFloat64: return "float64";
    case torch::kInt64: return "int64";
    case torch::kUInt8: return "uint8";
    default: throw Error(Msg() << "checkpoint: unsupported tensor dtype " << dtype);
  }
}

torch::Dtype DtypeFromName(const std::string& name, const std::string& origin) {
  if (name == "float32") return torch::kFloat32;
  if (name == "float64") return torch::kFloat64;
  if (name == "int64") return torch::kInt64;
  if (name == "uint8") return torch::kUInt8;
  throw Error(Msg() << origin << ": unknown tensor dtype '" << name << "'");
}

// Optimizer state is keyed by the parameter's TensorImpl: as a string in LibTorch 1.13, as a
// pointer in later versions.
template <typename Map>
typename Map::key_type StateKey(const Map&, const torch::Tensor& parameter) {
  if constexpr (std::is_same_v<typename Map::key_type, std::string>) {
    return c10::guts::to_string(parameter.unsafeGetTensorImpl());
  } else {
    return parameter.unsafeGetTensorImpl();
  }
}

}  // namespace

json ConfigToJson(const NetworkConfig& config) {
  json j;
  NetworkConfig copy = config;
  ForEachConfigField(copy, [&](const char* name, auto& value) { j[name] = value; });
  return j;
}

NetworkConfig ConfigFromJson(const json& j, const std::string& origin) {
  NetworkConfig config;
  ForEachConfigField(config, [&](const char* name, auto& value) {
    if (!j.contains(name)) {
      if (ConfigFieldMayBeAbsent(name)) return;
      throw Error(Msg() << origin << ": network config has no '" << name << "'");
    }
    try {
      value = j.at(name).get<std::decay_t<decltype(value)>>();
    } catch (const json::exception&) {
      throw Error(Msg() << origin << ": network config field '" << name << "' has the wrong type");
    }
  });
  try {
    config.Check();
  } catch (const std::invalid_argument& e) {
    throw Error(Msg() << origin << ": " << e.what());
  }
  return config;
}

void SaveCheckpoint(const Checkpoint& checkpoint, const fs::path& path) {
  json tensors = json::array();
  std::string data;
  for (const auto& [name, tensor] : checkpoint.tensors) {
    const torch::Tensor t = tensor.detach().cpu().contiguous();
    data.resize((data.size() + 63) / 64 * 64, '\0');
    const size_t nbytes = t.numel() * t.element_size();
    tensors.push_back({{"name", name}, {"dtype", DtypeName(t.scalar_type())}, {"shape", t.sizes().vec()}, {"offset", data.size()}, {"nbytes", nbytes}});
    data.append(static_cast<const char*>(t.data_ptr()), nbytes);
  }
  const json header = {{"format", "sparsenvs-checkpoint"}, {"version", kCheckpointVersion}, {"config", ConfigToJson(checkpoint.config)},
                       {"tensors", tensors}, {"meta", checkpoint.meta}};
  const std::string header_text = header.dump();
  std::string file(kMagic, 8);
  const uint64_t length = header_text.size();
  file.append(reinterpret_cast<const char*>(&length), 8);
  file += header_text;
  file.resize((file.size() + 63) / 64 * 64, ' ');
  file += data;
  WriteFileAtomic(path, file);
}

Checkpoint LoadCheckpoint(const fs::path& path) {
  const std::string origin = path.string();
  const std::string file = ReadFile(path);
  if (file.size() < 16 || std::memcmp(file.data(), kMagic, 8) != 0)
    throw Error(Msg() << origin << ": not a sparsenvs checkpoint (bad magic bytes)");
  uint64_t length = 0;
  std::memcpy(&length, file.data() + 8, 8);
  if (length > file.size() - 16) throw Error(Msg() << origin << ": truncated checkpoint header");
  json header;
  try {
    header = json::parse(file.substr(16, length));
  } catch (const json::parse_error& e) {
    throw Error(Msg() << origin << ": malformed checkpoint header (" << e.what() << ")");
  }
  if (!header.is_object() || header.value("format", json()) != "sparsenvs-checkpoint")
    throw Error(Msg() << origin << ": not a sparsenvs checkpoint");
  const json version = header.value("version", json());
  if (version != kCheckpointVersion)
    throw Error(Msg() << origin << ": checkpoint version " << version.dump() << " is not supported by this build (expects " << kCheckpointVersion
                      << ")");
  const size_t data_start = (16 + length + 63) / 64 * 64;
  Checkpoint checkpoint;
  try {
    const json config = header.value("config", json::object());
    if (!config.is_object()) throw Error(Msg() << origin << ": network config is not an object");
    checkpoint.config = ConfigFromJson(config, origin);
    checkpoint.meta = header.value("meta", json::object());
    if (!checkpoint.meta.is_object()) throw Error(Msg() << origin << ": checkpoint meta is not an object");
    for (const json& t : header.at("tensors")) {
      const std::string name = t.at("name");
      const auto shape = t.at("shape").get<std::vector<int64_t>>();
      const uint64_t offset = t.at("offset"), nbytes = t.at("nbytes");
      const torch::Dtype dtype = DtypeFromName(t.at("dtype"), origin);
      // The size the shape gives, checked before anything is allocated: no negative extent, no
      // product that overflows, nothing larger than the file holds.
      const uint64_t available = file.size() > data_start ? file.size() - data_start : 0;
      uint64_t bytes = c10::elementSize(dtype);
      for (int64_t extent : shape) {
        if (extent < 0) throw Error(Msg() << origin << ": tensor '" << name << "' has a negative extent");
        if (extent != 0 && bytes > available / static_cast<uint64_t>(extent)) bytes = available + 1;
        else bytes *= static_cast<uint64_t>(extent);
      }
      if (bytes != nbytes) throw Error(Msg() << origin << ": tensor '" << name << "' shape and size disagree");
      if (offset > available || nbytes > available - offset)
        throw Error(Msg() << origin << ": truncated checkpoint (tensor '" << name << "' runs past the end)");
      torch::Tensor tensor = torch::empty(shape, torch::TensorOptions().dtype(dtype));
      std::memcpy(tensor.data_ptr(), file.data() + data_start + offset, nbytes);
      checkpoint.tensors[name] = tensor;
    }
  } catch (const json::exception& e) {
    throw Error(Msg() << origin << ": malformed tensor table (" << e.what() << ")");
  }
  return checkpoint;
}

void PutWeights(Network& network, Checkpoint* checkpoint) {
  checkpoint->config = network->config;
  for (const auto& p : network->named_parameters()) checkpoint->tensors["model/" + p.key()] = p.value();
  for (const auto& b : network->named_buffers()) checkpoint->tensors["model/" + b.key()] = b.value();
}

void GetWeights(const Checkpoint& checkpoint, Network& network, const std::string& origin) {
  torch::NoGradGuard no_grad;
  auto copy = [&](const std::string& name, torch::Tensor& target) {
    const auto it = checkpoint.tensors.find("model/" + name);
    if (it == checkpoint.tensors.end()) throw Error(Msg() << origin << ": checkpoint has no weights for '" << name << "'");
    if (it->second.sizes() != target.sizes())
      throw Error(Msg() << origin << ": weights '" << name << "' have shape " << it->second.sizes() << ", the network expects " << target.sizes());
    target.copy_(it->second);
  };
  for (auto& p : network->named_parameters()) copy(p.key(), p.value());
  for (auto& b : network->named_buffers()) copy(b.key(), b.value());
}

Network NetworkFromCheckpoint(const Checkpoint& checkpoint, const std::string& origin) {
  Network network(checkpoint.config);
  GetWeights(checkpoint, network, origin);
  return network;
}

json PriorLegs(const Checkpoint& init, const std::string& path) {
  const json& meta = init.meta;
  json legs = meta.contains("legs") && meta.at("legs").is_array() ? meta.at("legs") : json::array();
  json leg = {{"weights", fs::path(path).filename().string()}};
  if (meta.contains("averaged_from") && meta.at("averaged_from").is_array()) leg["averaged_from"] = meta.at("averaged_from").size();
  else if (meta.contains("grown_from")) leg["grown_from_step"] = meta.value("grown_from_step", 0);
  else leg["steps"] = meta.value("step", 0);
  legs.push_back(leg);
  return legs;
}

std::string WeightsProvenance(const Checkpoint& checkpoint) {
  const json& meta = checkpoint.meta;
  if (meta.contains("averaged_from")) return Msg() << "the mean of " << meta["averaged_from"].size() << " checkpoints";
  Msg out;
  const int64_t step = meta.value("step", int64_t{0});
  out << "step " << step;
  if (meta.contains("legs") && meta.at("legs").is_array() && !meta.at("legs").empty()) {
    // Steps over the whole lineage; an average or a grown copy between legs is no step of its own.
    int64_t total = step, runs = 1, averages = 0;
    for (const json& leg : meta.at("legs")) {
      if (!leg.is_object()) continue;
      if (leg.contains("steps")) total += leg.value("steps", int64_t{0}), ++runs;
      averages += leg.contains("averaged_from");
    }
    out << "; " << total << " steps over " << runs << " training runs";
    if (averages > 0) out << " and " << averages << (averages == 1 ? " average" : " averages");
  } else if (meta.contains("options") && meta.at("options").is_object() && meta.at("options").value("init", std::string()).size() > 0) {
    // Weights trained before the lineage was recorded: only the leg's own start is known.
    out << " of a run trained on from " << fs::path(meta.at("options").value("init", std::string())).filename().string()
        << ", whose own runs the file does not record";
  }
  return out;
}

void PutAdamState(Network& network, torch::optim::Adam& adam, Checkpoint* checkpoint) {
  for (const auto& p : network->named_parameters()) {
    const auto it = adam.state().find(StateKey(adam.state(), p.value()));
    if (it == adam.state().end()) continue;
    const auto& state = static_cast<const torch::optim::AdamParamState&>(*it->second);
    checkpoint->tensors["adam/" + p.key() + "/exp_avg"] = state.exp_avg();
    checkpoint->tensors["adam/" + p.key() + "/exp_avg_sq"] = state.exp_avg_sq();
    checkpoint->tensors["adam/" + p.key() + "/step"] = torch::full({1}, static_cast<int64_t>(state.step()), torch::kInt64);
  }
}

bool HasAdamState(const Checkpoint& checkpoint) {
  return std::any_of(checkpoint.tensors.begin(), checkpoint.tensors.end(), [](const auto& t) { return t.first.rfind("adam/", 0) == 0; });
}

void GetAdamState(const Checkpoint& checkpoint, Network& network, torch::optim::Adam& adam) {
  for (const auto& p : network->named_parameters()) {
    const std::string prefix = "adam/" + p.key() + "/";
    const auto avg = checkpoint.tensors.find(prefix + "exp_avg");
    if (avg == checkpoint.tensors.end() || !p.value().requires_grad()) continue;  // not trained now, or not then
    auto state = std::make_unique<torch::optim::AdamParamState>();
    state->exp_avg(avg->second.clone());
    state->exp_avg_sq(checkpoint.tensors.at(prefix + "exp_avg_sq").clone());
    state->step(checkpoint.tensors.at(prefix + "step").item<int64_t>());
    adam.state()[StateKey(adam.state(), p.value())] = std::move(state);
  }
}

}  // namespace sparsenvs
