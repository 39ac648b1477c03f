#include "pipeline/render/weights.h"

#include <filesystem>

namespace sparsenvs {
namespace fs = std::filesystem;

std::string LocateWeights(const std::string& path) {
  fs::path p(path);
  if (!fs::exists(p) && path == kDefaultCheckpoint) {
    std::error_code error;
    const fs::path self = fs::read_symlink("/proc/self/exe", error);
    const fs::path installed = self.parent_path().parent_path() / kInstalledWeightsDir / p.filename();
    if (!error && fs::exists(installed)) p = installed;
    else if (fs::exists(fs::path(SPARSENVS_SOURCE_DIR) / p)) p = fs::path(SPARSENVS_SOURCE_DIR) / p;
  }
  return fs::exists(p) ? fs::absolute(p).lexically_normal().string() : path;
}

}  // namespace sparsenvs
