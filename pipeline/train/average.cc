#include "pipeline/train/average.h"

#include <cmath>

#include "io/check.h"

namespace sparsenvs {
using nlohmann::json;
namespace {

// Config fields that say how weights render (samples per ray, the background), not what shape they
// have: checkpoints that differ only in these can still be averaged.
bool RendersWithoutShapingWeights(const std::string& field) {
  return field == "coarse_samples" || field == "fine_samples" || field == "composite_background";
}

}  // namespace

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

void AverageOptions::Check() const {
  if (checkpoints.size() < 2) throw Error("give two or more --checkpoint files");
  if (!weights.empty() && weights.size() != checkpoints.size())
    throw Error(Msg() << weights.size() << " --weights for " << checkpoints.size() << " checkpoints");
}

Checkpoint AverageFiles(const AverageOptions& o) {
  std::vector<Checkpoint> checkpoints;
  for (const std::string& file : o.checkpoints) checkpoints.push_back(LoadCheckpoint(file));
  const Checkpoint mean = AverageCheckpoints(checkpoints, o.checkpoints, o.weights);
  SaveCheckpoint(mean, o.out);
  return mean;
}

}  // namespace sparsenvs
