#pragma once
// JSON files read in one place, so that every kind of malformed content (syntax, numbers out of a
// double's range, invalid UTF-8, a truncated file) becomes one error line naming the file.
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <type_traits>

namespace sparsenvs {

// Throws sparsenvs::Error "<path>: malformed JSON (...)[; hint]" on anything nlohmann rejects.
nlohmann::json ReadJsonFile(const std::filesystem::path& path, const std::string& hint = "");

// *out = value when value is a JSON value of T's kind (a boolean for bool, a number for a floating
// type, a whole number within T's range for an integer type: nlohmann's get<int>() of a larger
// number is undefined behaviour); false, *out untouched, otherwise.
template <typename T>
bool GetChecked(const nlohmann::json& value, T* out) {
  static_assert(std::is_arithmetic_v<T>);
  if constexpr (std::is_same_v<T, bool>) {
    if (!value.is_boolean()) return false;
    *out = value.get<bool>();
  } else if constexpr (std::is_integral_v<T>) {
    if (value.is_number_unsigned()) {
      if (value.get<uint64_t>() > static_cast<uint64_t>(std::numeric_limits<T>::max())) return false;
      *out = static_cast<T>(value.get<uint64_t>());
    } else if (value.is_number_integer()) {
      const int64_t v = value.get<int64_t>();
      if (v < static_cast<int64_t>(std::numeric_limits<T>::min()) || (v > 0 && static_cast<uint64_t>(v) > static_cast<uint64_t>(std::numeric_limits<T>::max())))
        return false;
      *out = static_cast<T>(v);
    } else if (value.is_number_float()) {  // a whole number written with a fraction, "1008.0"
      const double d = value.get<double>();
      if (!(d == std::floor(d) && d >= static_cast<double>(std::numeric_limits<T>::min()) && d <= static_cast<double>(std::numeric_limits<T>::max())))
        return false;
      *out = static_cast<T>(d);
    } else {
      return false;
    }
  } else {
    if (!value.is_number()) return false;
    *out = value.get<T>();
  }
  return true;
}

// *out = value when value is of T's kind: a number or a boolean through GetChecked, a string for a
// string type; false, *out untouched, otherwise.
template <typename T>
bool GetTyped(const nlohmann::json& value, T* out) {
  if constexpr (std::is_arithmetic_v<T>) {
    return GetChecked(value, out);
  } else {
    if (!value.is_string()) return false;
    *out = value.get<T>();
    return true;
  }
}

}  // namespace sparsenvs
