#include "io/digest.h"

#include <algorithm>
#include <cstdio>

#include "io/atomic_file.h"

namespace sparsenvs {
namespace fs = std::filesystem;
namespace {

constexpr uint64_t kFnvOffset = 14695981039346656037ull;
constexpr uint64_t kFnvPrime = 1099511628211ull;

uint64_t Fnv1a(const std::string& bytes, uint64_t hash = kFnvOffset) {
  for (unsigned char c : bytes) {
    hash ^= c;
    hash *= kFnvPrime;
  }
  return hash;
}

std::string Hex(uint64_t value) {
  char buffer[17];
  std::snprintf(buffer, sizeof(buffer), "%016llx", static_cast<unsigned long long>(value));
  return buffer;
}

}  // namespace

std::string DigestBytes(const std::string& bytes) { return Hex(Fnv1a(bytes)); }

std::string DigestFile(const fs::path& path) { return DigestBytes(ReadFile(path)); }

std::string DigestDirectory(const fs::path& dir) {
  std::vector<fs::path> files;
  for (const auto& entry : fs::recursive_directory_iterator(dir))
    if (entry.is_regular_file()) files.push_back(fs::relative(entry.path(), dir));
  std::sort(files.begin(), files.end());
  uint64_t hash = kFnvOffset;
  for (const fs::path& file : files) {
    hash = Fnv1a(file.generic_string() + '\0', hash);
    hash = Fnv1a(ReadFile(dir / file), hash);
  }
  return Hex(hash);
}

}  // namespace sparsenvs
