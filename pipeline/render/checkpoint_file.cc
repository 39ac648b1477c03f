#include "pipeline/render/checkpoint_file.h"

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <stdexcept>

#include "io/check.h"
#include "io/json_file.h"

namespace sparsenvs {
using nlohmann::json;
namespace {

TensorDtype DtypeFromName(const json& name, const std::string& origin) {
  for (TensorDtype dtype : {TensorDtype::kFloat32, TensorDtype::kFloat64, TensorDtype::kInt64, TensorDtype::kUInt8})
    if (name == TensorDtypeName(dtype)) return dtype;
  throw Error(Msg() << origin << ": unknown tensor dtype " << name.dump());
}

// A count the meta records (a step, a number of steps): a whole number in [0, 2^53], else 0.
int64_t Count(const json& object, const char* key) {
  if (!object.is_object() || !object.contains(key)) return 0;
  int64_t value = 0;
  return GetChecked(object.at(key), &value) && value >= 0 && value <= (int64_t{1} << 53) ? value : 0;
}

}  // namespace

const char* TensorDtypeName(TensorDtype dtype) {
  switch (dtype) {
    case TensorDtype::kFloat32: return "float32";
    case TensorDtype::kFloat64: return "float64";
    case TensorDtype::kInt64: return "int64";
    case TensorDtype::kUInt8: return "uint8";
  }
  return "?";
}

uint64_t TensorDtypeSize(TensorDtype dtype) {
  switch (dtype) {
    case TensorDtype::kFloat32: return 4;
    case TensorDtype::kFloat64: return 8;
    case TensorDtype::kInt64: return 8;
    case TensorDtype::kUInt8: return 1;
  }
  return 1;
}

json ConfigToJson(const NetworkConfig& config) {
  json j;
  NetworkConfig copy = config;
  ForEachConfigField(copy, [&](const char* name, auto& value) { j[name] = value; });
  return j;
}

NetworkConfig ConfigFromJson(const json& j, const std::string& origin) {
  if (!j.is_object()) throw Error(Msg() << origin << ": network config is not an object");
  NetworkConfig config;
  ForEachConfigField(config, [&](const char* name, auto& value) {
    if (!j.contains(name)) {
      if (ConfigFieldMayBeAbsent(name)) return;
      throw Error(Msg() << origin << ": network config has no '" << name << "'");
    }
    // Numbers through GetChecked: nlohmann's get<int>() of 1e21 is undefined behaviour (a fuzzer finding).
    if (!GetTyped(j.at(name), &value)) throw Error(Msg() << origin << ": network config field '" << name << "' has the wrong type or is out of range");
  });
  try {
    config.Check();
  } catch (const std::invalid_argument& e) {
    throw Error(Msg() << origin << ": " << e.what());
  }
  return config;
}

CheckpointLayout ReadCheckpointLayout(std::string_view file, const std::string& origin) {
  if (file.size() < 16 || std::memcmp(file.data(), kCheckpointMagic, 8) != 0)
    throw Error(Msg() << origin << ": not a sparsenvs checkpoint (bad magic bytes)");
  uint64_t length = 0;
  std::memcpy(&length, file.data() + 8, 8);
  if (length > file.size() - 16) throw Error(Msg() << origin << ": truncated checkpoint header");
  json header;
  try {
    header = json::parse(file.substr(16, length));
  } catch (const json::exception& e) {  // a syntax error, or a number beyond double's range (out_of_range)
    throw Error(Msg() << origin << ": malformed checkpoint header (" << e.what() << ")");
  }
  if (!header.is_object() || header.value("format", json()) != "sparsenvs-checkpoint")
    throw Error(Msg() << origin << ": not a sparsenvs checkpoint");
  const json version = header.value("version", json());
  if (version != kCheckpointVersion)
    throw Error(Msg() << origin << ": checkpoint version " << version.dump() << " is not supported by this build (expects " << kCheckpointVersion
                      << ")");
  CheckpointLayout layout;
  layout.data_start = (16 + length + 63) / 64 * 64;
  const uint64_t available = file.size() > layout.data_start ? file.size() - layout.data_start : 0;
  layout.config = ConfigFromJson(header.value("config", json::object()), origin);
  layout.meta = header.value("meta", json::object());
  if (!layout.meta.is_object()) throw Error(Msg() << origin << ": checkpoint meta is not an object");
  try {
    const json& tensors = header.at("tensors");
    if (!tensors.is_array()) throw Error(Msg() << origin << ": the tensor table is not a list");
    for (const json& t : tensors) {
      TensorRecord record;
      record.name = t.at("name").get<std::string>();
      record.shape = t.at("shape").get<std::vector<int64_t>>();
      record.offset = t.at("offset").get<uint64_t>();
      record.nbytes = t.at("nbytes").get<uint64_t>();
      record.dtype = DtypeFromName(t.at("dtype"), origin);
      // The size the shape gives, checked before anything is allocated: no negative extent, no
      // product that overflows, nothing larger than the file holds.
      uint64_t bytes = TensorDtypeSize(record.dtype);
      for (int64_t extent : record.shape) {
        if (extent < 0) throw Error(Msg() << origin << ": tensor '" << record.name << "' has a negative extent");
        if (extent != 0 && bytes > available / static_cast<uint64_t>(extent)) bytes = available + 1;
        else bytes *= static_cast<uint64_t>(extent);
      }
      if (bytes != record.nbytes) throw Error(Msg() << origin << ": tensor '" << record.name << "' shape and size disagree");
      if (record.offset > available || record.nbytes > available - record.offset)
        throw Error(Msg() << origin << ": truncated checkpoint (tensor '" << record.name << "' runs past the end)");
      layout.tensors.push_back(std::move(record));
    }
  } catch (const json::exception& e) {
    throw Error(Msg() << origin << ": malformed tensor table (" << e.what() << ")");
  }
  return layout;
}

int64_t CheckpointStep(const json& meta) { return Count(meta, "step"); }

json PriorLegs(const json& meta, const std::string& path) {
  json legs = meta.contains("legs") && meta.at("legs").is_array() ? meta.at("legs") : json::array();
  json leg = {{"weights", std::filesystem::path(path).filename().string()}};
  if (meta.contains("averaged_from") && meta.at("averaged_from").is_array()) leg["averaged_from"] = meta.at("averaged_from").size();
  else if (meta.contains("grown_from")) leg["grown_from_step"] = Count(meta, "grown_from_step");
  else leg["steps"] = Count(meta, "step");
  legs.push_back(leg);
  return legs;
}

std::string WeightsProvenance(const json& meta) {
  if (!meta.is_object()) return "step 0";
  if (meta.contains("averaged_from") && meta.at("averaged_from").is_array())
    return Msg() << "the mean of " << meta.at("averaged_from").size() << " checkpoints";
  Msg out;
  const int64_t step = Count(meta, "step");
  out << "step " << step;
  const json& options = meta.contains("options") ? meta.at("options") : json();
  const json& init = options.is_object() && options.contains("init") ? options.at("init") : json();
  if (meta.contains("legs") && meta.at("legs").is_array() && !meta.at("legs").empty()) {
    // Steps over the whole lineage; an average or a grown copy between legs is no step of its own.
    // Each count is at most 2^53 and the sum stops at 2^62: no file's legs overflow it.
    int64_t total = step, runs = 1, averages = 0;
    for (const json& leg : meta.at("legs")) {
      if (!leg.is_object()) continue;
      if (leg.contains("steps")) total = std::min(total + Count(leg, "steps"), int64_t{1} << 62), ++runs;
      averages += leg.contains("averaged_from");
    }
    out << "; " << total << " steps over " << runs << " training runs";
    if (averages > 0) out << " and " << averages << (averages == 1 ? " average" : " averages");
  } else if (init.is_string() && !init.get<std::string>().empty()) {
    // Weights trained before the lineage was recorded: only the leg's own start is known.
    out << " of a run trained on from " << std::filesystem::path(init.get<std::string>()).filename().string()
        << ", whose own runs the file does not record";
  }
  return out;
}

std::string CheckpointPreamble(const NetworkConfig& config, const json& meta, const std::vector<TensorRecord>& tensors) {
  json table = json::array();
  for (const TensorRecord& t : tensors)
    table.push_back({{"name", t.name}, {"dtype", TensorDtypeName(t.dtype)}, {"shape", t.shape}, {"offset", t.offset}, {"nbytes", t.nbytes}});
  const json header = {{"format", "sparsenvs-checkpoint"}, {"version", kCheckpointVersion}, {"config", ConfigToJson(config)},
                       {"tensors", table}, {"meta", meta}};
  const std::string header_text = header.dump();
  std::string preamble(kCheckpointMagic, 8);
  const uint64_t length = header_text.size();
  preamble.append(reinterpret_cast<const char*>(&length), 8);
  preamble += header_text;
  preamble.resize((preamble.size() + 63) / 64 * 64, ' ');
  return preamble;
}

}  // namespace sparsenvs
