#include "io/json_file.h"

#include "io/atomic_file.h"
#include "io/check.h"

namespace sparsenvs {

nlohmann::json ReadJsonFile(const std::filesystem::path& path, const std::string& hint) {
  const std::string text = ReadFile(path);
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    throw Error(Msg() << path.string() << ": malformed JSON (" << e.what() << ")" << (hint.empty() ? "" : "; ") << hint);
  }
}

}  // namespace sparsenvs
