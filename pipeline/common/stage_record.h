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
#include <type_traits>

#include "io/check.h"
#include "io/json_file.h"

namespace sparsenvs {

// The stages' names, as the manifest and the command line spell them.
struct StageName {
  static constexpr char kVideo[] = "video", kSfm[] = "sfm", kImport[] = "import", kRegister[] = "register",
                        kNormalize[] = "normalize", kInfer[] = "infer", kFinetune[] = "finetune", kRender[] = "render", kEval[] = "eval";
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

namespace record_detail {

struct AnyField {
  template <typename Member>
  void operator()(const char*, Member, Recorded) const {}
};
// A record type: one with a Fields list (a record may hold another as one of its fields, written
// as a JSON object of all its fields).
template <typename T, typename = void>
struct HasFields : std::false_type {};
template <typename T>
struct HasFields<T, std::void_t<decltype(T::Fields(AnyField{}))>> : std::true_type {};

template <typename T>
nlohmann::json ToJson(const T& value) {
  if constexpr (HasFields<T>::value) {
    nlohmann::json object = nlohmann::json::object();
    T::Fields([&](const char* key, auto member, Recorded) { object[key] = ToJson(value.*member); });
    return object;
  } else {
    return value;
  }
}

// `json` into *value, refused unless it is of the field's kind and, for an integer, in its range
// (GetTyped).
template <typename T>
void FromJson(const nlohmann::json& json, T* value, const std::string& where) {
  auto refuse = [&] {
    throw Error(Msg() << where << " is " << json.type_name() << (json.is_number() ? " " + json.dump() : "") << ", not what the stage writes there");
  };
  if constexpr (HasFields<T>::value) {
    if (!json.is_object()) refuse();
    T::Fields([&](const char* key, auto member, Recorded) {
      if (json.contains(key)) FromJson(json.at(key), &(value->*member), where + "." + key);
    });
  } else {
    if (!GetTyped(json, value)) refuse();
  }
}

}  // namespace record_detail

// The record's params.
template <typename Record>
nlohmann::json RecordParams(const Record& record) {
  nlohmann::json params = nlohmann::json::object();
  const Record initial{};
  Record::Fields([&](const char* key, auto member, Recorded how) {
    nlohmann::json value = record_detail::ToJson(record.*member);
    if (how == Recorded::kAlways || value != record_detail::ToJson(initial.*member)) params[key] = std::move(value);
  });
  return params;
}

// The record that `params` hold: an absent key reads as the field's initial value. A value of
// another kind than the field's, or an integer out of its range, throws sparsenvs::Error naming
// `origin` and the key.
template <typename Record>
Record ReadRecord(const nlohmann::json& params, const std::string& origin = "the stage record") {
  Record record{};
  record_detail::FromJson(params, &record, origin);
  return record;
}

// Whether `params` (a stage's recorded params) hold the options of `wanted`: each kAlways key present
// and equal, each kWhenSet key equal where present and at its initial value where absent.
template <typename Record>
bool RecordMatches(const Record& wanted, const nlohmann::json& params) {
  const Record initial{};
  bool same = params.is_object();
  Record::Fields([&](const char* key, auto member, Recorded how) {
    if (how == Recorded::kResolved || !same) return;
    const nlohmann::json value = record_detail::ToJson(wanted.*member);
    if (!params.contains(key)) same = how == Recorded::kWhenSet && value == record_detail::ToJson(initial.*member);
    else same = params.at(key) == value;
  });
  return same;
}

}  // namespace sparsenvs
