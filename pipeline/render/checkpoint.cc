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

TensorDtype FromTorch(torch::Dtype dtype) {
  switch (dtype) {
    case torch::kFloat32: return TensorDtype::kFloat32;
    case torch::kFloat64: return TensorDtype::kFloat64;
    case torch::kInt64: return TensorDtype::kInt64;
    case torch::kUInt8: return TensorDtype::kUInt8;
    default: throw Error(Msg() << "checkpoint: unsupported tensor dtype " << dtype);
  }
}

torch::Dtype ToTorch(TensorDtype dtype) {
  switch (dtype) {
    case TensorDtype::kFloat32: return torch::kFloat32;
    case TensorDtype::kFloat64: return torch::kFloat64;
    case TensorDtype::kInt64: return torch::kInt64;
    case TensorDtype::kUInt8: return torch::kUInt8;
  }
  return torch::kFloat32;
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

void SaveCheckpoint(const Checkpoint& checkpoint, const fs::path& path) {
  std::vector<TensorRecord> records;
  std::vector<torch::Tensor> contiguous;
  uint64_t end = 0;
  for (const auto& [name, tensor] : checkpoint.tensors) {
    contiguous.push_back(tensor.detach().cpu().contiguous());
    const torch::Tensor& t = contiguous.back();
    TensorRecord record{name, FromTorch(t.scalar_type()), t.sizes().vec(), (end + 63) / 64 * 64, 0};
    record.nbytes = static_cast<uint64_t>(t.numel()) * t.element_size();
    end = record.offset + record.nbytes;
    records.push_back(std::move(record));
  }
  std::string file = CheckpointPreamble(checkpoint.config, checkpoint.meta, records);
  const size_t data_start = file.size();
  file.resize(data_start + end, '\0');
  for (size_t i = 0; i < records.size(); ++i)
    std::memcpy(file.data() + data_start + records[i].offset, contiguous[i].data_ptr(), records[i].nbytes);
  WriteFileAtomic(path, file);
}

Checkpoint LoadCheckpoint(const fs::path& path) {
  const std::string origin = path.string();
  const std::string file = ReadFile(path);
  const CheckpointLayout layout = ReadCheckpointLayout(file, origin);
  Checkpoint checkpoint;
  checkpoint.config = layout.config;
  checkpoint.meta = layout.meta;
  checkpoint.origin = origin;
  for (const TensorRecord& t : layout.tensors) {
    torch::Tensor tensor = torch::empty(t.shape, torch::TensorOptions().dtype(ToTorch(t.dtype)));
    std::memcpy(tensor.data_ptr(), file.data() + layout.data_start + t.offset, t.nbytes);
    checkpoint.tensors[t.name] = tensor;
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
