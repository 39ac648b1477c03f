#include "pipeline/train/grow.h"

#include <vector>

#include "io/check.h"

namespace sparsenvs {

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

Checkpoint GrowCheckpoint(const Checkpoint& from, const Growth& growth, const std::string& origin) {
  torch::manual_seed(0);  // the fresh incoming weights of new units
  Network network = GrowNetwork(from, GrownConfig(from.config, growth, origin), origin);
  Checkpoint grown;
  grown.config = network->config;
  PutWeights(network, &grown);
  grown.meta = {{"grown_from", origin}, {"grown_from_step", from.meta.value("step", 0)}};
  return grown;
}

void GrowOptions::Check() const {
  for (int size : {growth.density_hidden, growth.color_hidden, growth.fusion_layers, growth.enc_channels_1, growth.enc_channels_2,
                   growth.enc_channels_3, growth.ray_position_frequencies})
    if (size < 0) throw Error("grow: sizes must be >= 0 (0: keep)");
}

Checkpoint GrowFile(const GrowOptions& o) {
  const Checkpoint grown = GrowCheckpoint(LoadCheckpoint(o.checkpoint), o.growth, o.checkpoint);
  SaveCheckpoint(grown, o.out);
  return grown;
}

}  // namespace sparsenvs
