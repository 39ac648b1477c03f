#include "tests/fuzz/fuzz_target.h"

#include <fstream>
#include <unistd.h>

namespace sparsenvs::fuzz {
namespace fs = std::filesystem;

std::map<std::string, Target>& Targets() {
  static std::map<std::string, Target> targets;
  return targets;
}

fs::path FreshScratch() {
  // In memory where the system has it: a fuzzer writes its input hundreds of times a second.
  static const fs::path dir = [] {
    const fs::path base = fs::is_directory("/dev/shm") ? fs::path("/dev/shm") : fs::temp_directory_path();
    const fs::path d = base / ("sparsenvs-fuzz-" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
  }();
  for (const auto& entry : fs::directory_iterator(dir)) fs::remove_all(entry.path());
  return dir;
}

fs::path WriteInput(const std::string& name, const uint8_t* data, size_t size) {
  const fs::path path = FreshScratch() / name;
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

}  // namespace sparsenvs::fuzz
