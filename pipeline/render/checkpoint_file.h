#pragma once
// The checkpoint file's layout, read and checked without LibTorch (docs/design.md §4): "SNVCKPT1", a
// little-endian uint64 header length, a JSON header (format version, network config, each tensor's
// name, dtype, shape and byte offset, free-form metadata), then the raw little-endian tensor data,
// 64-byte aligned. checkpoint.h turns a layout into tensors; the fuzz harness reads layouts alone.
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "io/check.h"
#include "io/json_file.h"
#include "model/network_config.h"

namespace sparsenvs {

constexpr int kCheckpointVersion = 1;
constexpr char kCheckpointMagic[8] = {'S', 'N', 'V', 'C', 'K', 'P', 'T', '1'};

enum class TensorDtype { kFloat32, kFloat64, kInt64, kUInt8 };
const char* TensorDtypeName(TensorDtype dtype);
uint64_t TensorDtypeSize(TensorDtype dtype);

struct TensorRecord {
  std::string name;
  TensorDtype dtype = TensorDtype::kFloat32;
  std::vector<int64_t> shape;
  uint64_t offset = 0;  // from the start of the tensor data
  uint64_t nbytes = 0;
};

struct CheckpointLayout {
  NetworkConfig config;
  nlohmann::json meta = nlohmann::json::object();
  std::vector<TensorRecord> tensors;
  uint64_t data_start = 0;  // where the tensor data begins in the file
};

nlohmann::json ConfigToJson(const NetworkConfig& config);
// Throws sparsenvs::Error naming `origin` for a missing or mistyped field.
NetworkConfig ConfigFromJson(const nlohmann::json& json, const std::string& origin);

// The header of a checkpoint file's bytes, checked against them: every tensor's size follows from
// its shape (no negative extent, no product that overflows) and lies inside the file. Throws
// sparsenvs::Error naming `origin` for a wrong magic, version, a truncated file or a header that
// does not describe the data; nothing is sized from the header before that check.
CheckpointLayout ReadCheckpointLayout(std::string_view file, const std::string& origin);

// Where the weights come from, for logs, from a checkpoint's meta: "step 20001", "step 6000; 64981
// steps over 6 training runs and 1 average" where the file records the runs its --init weights came
// from (meta "legs", which `train` writes), or "the mean of 6 checkpoints" for an average. A field of
// the wrong type or out of range (the meta is the file's) counts as absent.
std::string WeightsProvenance(const nlohmann::json& meta);
// The meta's "step" as WeightsProvenance reads it (0 when absent, of the wrong type or out of range).
int64_t CheckpointStep(const nlohmann::json& meta);
// The runs behind --init weights read from `path`, for the meta of a run trained on from them: their
// own "legs", then one for them ({"weights": file name, "steps": N}, or "averaged_from" / "grown_from_step").
nlohmann::json PriorLegs(const nlohmann::json& meta, const std::string& path);

// A value the meta records (a number through GetChecked, a string, or a JSON array): `fallback`
// when absent; throws Error naming `origin` and the key when it is of another type or out of range.
template <typename T>
T MetaValue(const nlohmann::json& meta, const std::string& key, T fallback, const std::string& origin) {
  if (!meta.is_object() || !meta.contains(key)) return fallback;
  const nlohmann::json& value = meta.at(key);
  T out = fallback;
  bool ok = false;
  if constexpr (std::is_same_v<T, nlohmann::json>) ok = value.is_array() && (out = value, true);
  else ok = GetTyped(value, &out);
  if (!ok) throw Error(Msg() << origin << ": checkpoint meta '" << key << "' is " << value.dump().substr(0, 40) << ", of the wrong type or out of range");
  return out;
}

// The bytes before the tensor data: magic, length, the header describing `tensors`, padding to 64 bytes.
std::string CheckpointPreamble(const NetworkConfig& config, const nlohmann::json& meta, const std::vector<TensorRecord>& tensors);

}  // namespace sparsenvs
