#include "pipeline/checkpoint.h"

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

// Config fields that say how weights render (samples per ray, the background), not what shape they
// have: checkpoints that differ only in these can still be averaged.
bool RendersWithoutShapingWeights(const std::string& field) {
  return field == "coarse_samples" || field == "fine_samples" || field == "composite_background";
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
  if (header.value("format", "") != "sparsenvs-checkpoint") throw Error(Msg() << origin << ": not a sparsenvs checkpoint");
  const int version = header.value("version", -1);
  if (version != kCheckpointVersion)
    throw Error(Msg() << origin << ": checkpoint version " << version << " is not supported by this build (expects " << kCheckpointVersion << ")");
  const size_t data_start = (16 + length + 63) / 64 * 64;
  Checkpoint checkpoint;
  checkpoint.config = ConfigFromJson(header.value("config", json::object()), origin);
  checkpoint.meta = header.value("meta", json::object());
  try {
    for (const json& t : header.at("tensors")) {
      const std::string name = t.at("name");
      const auto shape = t.at("shape").get<std::vector<int64_t>>();
      const size_t offset = t.at("offset"), nbytes = t.at("nbytes");
      const torch::Dtype dtype = DtypeFromName(t.at("dtype"), origin);
      torch::Tensor tensor = torch::empty(shape, torch::TensorOptions().dtype(dtype));
      if (static_cast<size_t>(tensor.numel() * tensor.element_size()) != nbytes)
        throw Error(Msg() << origin << ": tensor '" << name << "' shape and size disagree");
      if (data_start + offset + nbytes > file.size() || data_start + offset < data_start)
        throw Error(Msg() << origin << ": truncated checkpoint (tensor '" << name << "' runs past the end)");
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

Checkpoint AverageCheckpoints(const std::vector<Checkpoint>& checkpoints, const std::vector<std::string>& origins,
                              std::vector<double> weights) {
  if (checkpoints.empty() || origins.size() != checkpoints.size()) throw Error("average: needs at least one checkpoint and one name per checkpoint");
  if (weights.empty()) weights.assign(checkpoints.size(), 1.0);
  if (weights.size() != checkpoints.size())
    throw Error(Msg() << weights.size() << " weights for " << checkpoints.size() << " checkpoints");
  double total = 0;
  for (double w : weights) {
    if (!(w >= 0) || !std::isfinite(w)) throw Error(Msg() << "weight " << w << " is not a finite number >= 0");
    total += w;
  }
  if (!(total > 0)) throw Error("the weights sum to zero");

  const Checkpoint& first = checkpoints.front();
  const json config = ConfigToJson(first.config);
  auto model_tensors = [](const Checkpoint& c) {
    std::map<std::string, torch::Tensor> model;
    for (const auto& [name, tensor] : c.tensors)
      if (name.rfind("model/", 0) == 0) model.emplace(name, tensor);
    return model;
  };
  const std::map<std::string, torch::Tensor> reference = model_tensors(first);
  if (reference.empty()) throw Error(Msg() << origins[0] << ": checkpoint holds no model weights");
  Checkpoint mean;
  mean.config = first.config;
  std::map<std::string, torch::Tensor> sums;
  json inputs = json::array();
  for (size_t i = 0; i < checkpoints.size(); ++i) {
    const json other = ConfigToJson(checkpoints[i].config);
    for (const auto& [field, value] : config.items()) {
      if (other.at(field) == value) continue;
      if (RendersWithoutShapingWeights(field)) {
        mean.meta["config_kept_from_first"][field] = value;
        continue;
      }
      throw Error(Msg() << origins[i] << ": network config '" << field << "' is " << other.at(field).dump() << ", "
                          << origins[0] << " has " << value.dump() << " (only one network's weights can be averaged)");
    }
    const std::map<std::string, torch::Tensor> model = model_tensors(checkpoints[i]);
    for (const auto& [name, tensor] : model)
      if (!reference.count(name)) throw Error(Msg() << origins[i] << ": tensor '" << name << "' is not in " << origins[0]);
    for (const auto& [name, tensor] : reference) {
      const auto it = model.find(name);
      if (it == model.end()) throw Error(Msg() << origins[i] << ": has no tensor '" << name << "'");
      const torch::Tensor& t = it->second;
      if (t.sizes() != tensor.sizes() || t.scalar_type() != tensor.scalar_type())
        throw Error(Msg() << origins[i] << ": tensor '" << name << "' is " << t.scalar_type() << " " << t.sizes() << ", "
                          << origins[0] << " has " << tensor.scalar_type() << " " << tensor.sizes());
      if (!at::isFloatingType(t.scalar_type())) {
        if (!torch::equal(t, tensor)) throw Error(Msg() << origins[i] << ": tensor '" << name << "' is not a float and differs");
        continue;
      }
      torch::Tensor term = t.to(torch::kDouble) * weights[i];
      auto [sum, fresh] = sums.try_emplace(name, term);
      if (!fresh) sum->second += term;
    }
    inputs.push_back({{"file", origins[i]}, {"step", checkpoints[i].meta.value("step", 0)}, {"weight", weights[i] / total}});
  }
  for (const auto& [name, tensor] : reference) {
    const auto sum = sums.find(name);
    mean.tensors[name] = sum == sums.end() ? tensor.clone() : (sum->second / total).to(tensor.scalar_type());
  }
  mean.meta["averaged_from"] = inputs;
  return mean;
}

std::string WeightsProvenance(const Checkpoint& checkpoint) {
  const json& meta = checkpoint.meta;
  if (meta.contains("averaged_from")) return Msg() << "the mean of " << meta["averaged_from"].size() << " checkpoints";
  return Msg() << "step " << meta.value("step", 0);
}

NetworkConfig GrownConfig(const NetworkConfig& from, const Growth& growth, const std::string& origin) {
  NetworkConfig to = from;
  auto grow = [&](int wanted, int* field, const char* name) {
    if (wanted == 0) return;
    if (wanted < *field) throw Error(Msg() << origin << ": " << name << " " << *field << " cannot shrink to " << wanted);
    *field = wanted;
  };
  grow(growth.density_hidden, &to.density_hidden, "density_hidden");
  grow(growth.color_hidden, &to.color_hidden, "color_hidden");
  grow(growth.fusion_layers, &to.fusion_layers, "fusion_layers");
  grow(growth.enc_channels_1, &to.enc_channels_1, "enc_channels_1");
  grow(growth.enc_channels_2, &to.enc_channels_2, "enc_channels_2");
  grow(growth.enc_channels_3, &to.enc_channels_3, "enc_channels_3");
  to.pixel_colours = from.pixel_colours || growth.pixel_colours;
  if (growth.ray_position_frequencies != 0) {
    if (from.ray_position_frequencies != 0 && from.ray_position_frequencies != growth.ray_position_frequencies)
      throw Error(Msg() << origin << ": the ray position code has " << from.ray_position_frequencies << " frequencies and cannot change to "
                        << growth.ray_position_frequencies);
    to.ray_position_frequencies = growth.ray_position_frequencies;
  }
  if (to.fusion_layers != from.fusion_layers && from.fusion != "vit")
    throw Error(Msg() << origin << ": only a \"vit\" fusion can take more layers (this one is \"" << from.fusion << "\")");
  return to;
}

namespace {

// The sizes of the parts of a layer's input, in order: two for a feature-net decoder layer, which
// reads an upsampled map concatenated with the encoder's skip, one (`width`) for any other layer.
std::vector<int64_t> InputParts(const std::string& name, const NetworkConfig& c, int64_t width) {
  if (name == "feature_net.up1.weight") return {c.enc_channels_4, c.enc_channels_3};
  if (name == "feature_net.up2.weight") return {c.enc_channels_3, c.enc_channels_2};
  return {width};
}

// Where each old input column lands in the grown layer: part i's old channels at the start of its new range.
torch::Tensor OldInputColumns(const std::vector<int64_t>& old_parts, const std::vector<int64_t>& new_parts) {
  std::vector<int64_t> columns;
  int64_t offset = 0;
  for (size_t i = 0; i < old_parts.size(); ++i) {
    for (int64_t j = 0; j < old_parts[i]; ++j) columns.push_back(offset + j);
    offset += new_parts[i];
  }
  return torch::tensor(columns, torch::kInt64);
}

}  // namespace

Network GrowNetwork(const Checkpoint& checkpoint, const NetworkConfig& to, const std::string& origin) {
  // Only the sizes GrownConfig changes may differ: any other change would alter the function.
  const Growth growth{to.density_hidden, to.color_hidden, to.fusion_layers, to.enc_channels_1, to.enc_channels_2, to.enc_channels_3,
                      to.pixel_colours, to.ray_position_frequencies};
  if (ConfigToJson(GrownConfig(checkpoint.config, growth, origin)) != ConfigToJson(to))
    throw Error(Msg() << origin
                      << ": only density_hidden, color_hidden, fusion_layers and enc_channels_1-3 can grow, and pixel_colours or a ray "
                         "position code be added");
  Network network(to);
  torch::NoGradGuard no_grad;
  auto fill = [&](const std::string& name, torch::Tensor& target) {
    const auto it = checkpoint.tensors.find("model/" + name);
    if (it == checkpoint.tensors.end()) return false;
    const torch::Tensor& old = it->second;
    if (old.dim() != target.dim()) throw Error(Msg() << origin << ": weights '" << name << "' have " << old.dim() << " dimensions, the grown network " << target.dim());
    for (int64_t d = 0; d < old.dim(); ++d)
      if (old.size(d) > target.size(d) || (d >= 2 && old.size(d) != target.size(d)))
        throw Error(Msg() << origin << ": weights '" << name << "' do not fit the grown network's " << target.sizes());
    if (old.dim() < 2) {
      target.narrow(0, 0, old.size(0)).copy_(old);
      return true;
    }
    // A weight [out, in, ...]: the old outputs keep their weights on the old inputs and must not see
    // the new ones. Each part of a concatenated input keeps its old channels at its new offset.
    const torch::Tensor columns = OldInputColumns(InputParts(name, checkpoint.config, old.size(1)), InputParts(name, to, target.size(1)));
    if (columns.size(0) != old.size(1)) throw Error(Msg() << origin << ": weights '" << name << "' have " << old.size(1) << " inputs, expected " << columns.size(0));
    target.narrow(0, 0, old.size(0)).zero_().index_copy_(1, columns, old);
    return true;
  };
  const std::string appended = "fusion_layers.";
  for (auto& p : network->named_parameters()) {
    if (fill(p.key(), p.value())) continue;
    // Parameters the checkpoint lacks belong to appended fusion layers or an added position code;
    // anything else is an error. The code's map starts at zero: the tokens are as they were.
    const std::string& name = p.key();
    if (name.rfind("ray_position.", 0) == 0 && checkpoint.config.ray_position_frequencies == 0) {
      p.value().zero_();
      continue;
    }
    const bool in_new_layer = name.rfind(appended, 0) == 0 && std::stoi(name.substr(appended.size())) >= checkpoint.config.fusion_layers;
    if (!in_new_layer) throw Error(Msg() << origin << ": checkpoint has no weights for '" << name << "'");
    // x + Attn(LN x) + FFN(LN ...): with both output projections zero the layer is the identity.
    const bool output = name.find(".attention.out.") != std::string::npos || name.find(".ffn2.") != std::string::npos;
    if (output) p.value().zero_();
  }
  for (auto& b : network->named_buffers())
    if (!fill(b.key(), b.value())) throw Error(Msg() << origin << ": checkpoint has no buffer '" << b.key() << "'");
  return network;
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
