#pragma once
// A stage's record as one typed list: each field's key in the manifest's params, how it is written,
// and the value a record without it means (the field's initial value in the record struct). The
// list serves writing the record, reading it back and deciding whether the stage is up to date, as
// NetworkConfig's ForEachConfigField serves JSON, flags and printing.
//
// A record struct lists its fields once:
//   struct EvalRecord {
//     std::string lpips;
//     template <typename F> static void Fields(F&& f) { f("lpips", &EvalRecord::lpips, Recorded::kAlways); }
//   };
#include <nlohmann/json.hpp>
#include <string>

namespace sparsenvs {

// The stages' names, as the manifest and the command line spell them.
struct StageName {
  static constexpr char kSfm[] = "sfm", kImport[] = "import", kRegister[] = "register", kNormalize[] = "normalize",
                        kInfer[] = "infer", kFinetune[] = "finetune", kRender[] = "render", kEval[] = "eval";
};

enum class Recorded {
  // Always written. A record without the key is out of date, and reads as the initial value.
  kAlways,
  // Written only where it differs from the initial value (an option added after records were
  // written: those records, which lack it, read as what the stage then did).
  kWhenSet,
  // What the stage resolved as it ran (a path, a count): written once set, read, never compared.
  kResolved,
};

// The record's params.
template <typename Record>
nlohmann::json RecordParams(const Record& record) {
  nlohmann::json params = nlohmann::json::object();
  const Record initial{};
  Record::Fields([&](const char* key, auto member, Recorded how) {
    if (how == Recorded::kAlways || nlohmann::json(record.*member) != nlohmann::json(initial.*member)) params[key] = record.*member;
  });
  return params;
}

// The record that `params` hold: an absent key reads as the field's initial value. Throws
// nlohmann::json's error for a value of the wrong type.
template <typename Record>
Record ReadRecord(const nlohmann::json& params) {
  Record record{};
  Record::Fields([&](const char* key, auto member, Recorded) {
    if (params.contains(key)) params.at(key).get_to(record.*member);
  });
  return record;
}

// Whether `params` (a stage's recorded params) hold the options of `wanted`: each kAlways key present
// and equal, each kWhenSet key equal where present and at its initial value where absent.
template <typename Record>
bool RecordMatches(const Record& wanted, const nlohmann::json& params) {
  const Record initial{};
  bool same = true;
  Record::Fields([&](const char* key, auto member, Recorded how) {
    if (how == Recorded::kResolved || !same) return;
    if (!params.contains(key)) same = how == Recorded::kWhenSet && nlohmann::json(wanted.*member) == nlohmann::json(initial.*member);
    else same = params.at(key) == nlohmann::json(wanted.*member);
  });
  return same;
}

}  // namespace sparsenvs
