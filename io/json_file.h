#pragma once
// JSON files read in one place, so that every kind of malformed content (syntax, numbers out of a
// double's range, invalid UTF-8, a truncated file) becomes one error line naming the file.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

namespace sparsenvs {

// Throws sparsenvs::Error "<path>: malformed JSON (...)[; hint]" on anything nlohmann rejects.
nlohmann::json ReadJsonFile(const std::filesystem::path& path, const std::string& hint = "");

}  // namespace sparsenvs
