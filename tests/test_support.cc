#include "tests/test_support.h"

#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <fstream>

#include "io/atomic_file.h"
#include "io/digest.h"

namespace sparsenvs::testing {
namespace fs = std::filesystem;

fs::path DataDir() {
  if (const char* env = std::getenv("SPARSENVS_DATA")) return env;
  return SPARSENVS_DATA_DIR;
}

bool HaveData(const std::string& relative, std::string* why) {
  const fs::path p = DataDir() / relative;
  if (fs::exists(p)) return true;
  *why = "needs " + p.string() + " (set SPARSENVS_DATA to the shared data folder); skipped";
  return false;
}

TempDir::TempDir() {
  static std::atomic<int> counter{0};
  path_ = fs::temp_directory_path() / ("sparsenvs-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
  fs::remove_all(path_);
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

namespace {
std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}
}  // namespace

CliResult RunCli(const std::vector<std::string>& args) {
  TempDir capture;
  std::string command = Quote(SPARSENVS_BINARY);
  for (const std::string& a : args) command += " " + Quote(a);
  command += " >" + Quote((capture / "out").string()) + " 2>" + Quote((capture / "err").string());
  const int raw = std::system(command.c_str());
  CliResult result;
  result.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : 128 + WTERMSIG(raw);
  result.out = ReadFile(capture / "out");
  result.err = ReadFile(capture / "err");
  return result;
}

bool HaveProgram(const std::string& name) {
  return std::system(("command -v " + Quote(name) + " >/dev/null 2>&1").c_str()) == 0;
}

std::map<std::string, std::string> Snapshot(const fs::path& dir) {
  std::map<std::string, std::string> files;
  if (!fs::exists(dir)) return files;
  for (const auto& entry : fs::recursive_directory_iterator(dir))
    files[fs::relative(entry.path(), dir).generic_string()] = entry.is_regular_file() ? DigestFile(entry.path()) : "dir";
  return files;
}

void WriteBytes(const fs::path& path, const std::string& bytes) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}

}  // namespace sparsenvs::testing
