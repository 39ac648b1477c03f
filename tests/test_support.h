#pragma once
// Helpers shared by the tests: the data folder, temporary folders, running the CLI, and
// snapshots of a folder's contents (to prove that a failed command changed nothing).
#include <gtest/gtest.h>
#include <sys/types.h>

#include <algorithm>
#include <filesystem>
#include <functional>
#include <map>
#include <string>

#include "io/scene.h"

namespace sparsenvs::testing {

// SPARSENVS_DATA (environment) or the configured default ../shared/data.
std::filesystem::path DataDir();
// True when the data exists. When it does not, the test is skipped with a message, or failed when
// SPARSENVS_REQUIRE_DATA=1 (CI sets it, so data tests cannot silently skip there).
bool HaveData(const std::string& relative, std::string* why);
#define SPARSENVS_REQUIRE_DATA(relative)                                             \
  do {                                                                               \
    std::string why_;                                                                \
    if (!::sparsenvs::testing::HaveData(relative, &why_)) {                          \
      if (std::getenv("SPARSENVS_REQUIRE_DATA")) FAIL() << why_;                     \
      GTEST_SKIP() << why_;                                                          \
    }                                                                                \
  } while (0)

// A fresh folder, removed when the object goes away.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

struct CliResult {
  int status = -1;
  std::string out, err;
};
// Runs the built sparsenvs binary with `args` (each shell-quoted).
CliResult RunCli(const std::vector<std::string>& args);
// Starts the built sparsenvs binary with `args` in the background, stdout and stderr into `log`,
// with `env` added to its environment; in a process group of its own (pgid = pid) when asked, so
// that the whole tree can be signalled. `log` exists (empty) on return. Returns its pid.
pid_t SpawnCli(const std::vector<std::string>& args, const std::filesystem::path& log, const std::map<std::string, std::string>& env = {},
               bool own_process_group = false);
// `s` in single quotes for a shell command line.
std::string Quote(const std::string& s);
// Runs a shell command line, capturing its stdout and stderr.
CliResult RunShell(const std::string& command);
// How many lines `text` holds (its newlines): a failed command prints exactly one.
inline int LineCount(const std::string& text) { return static_cast<int>(std::count(text.begin(), text.end(), '\n')); }
bool HaveProgram(const std::string& name);
// Whether a program that scripts/setup.sh installs is on the PATH; under CI (SPARSENVS_REQUIRE_DATA
// set) its absence is also a failure.
bool HaveInstalledProgram(const std::string& name);
inline bool HaveColmap() { return HaveInstalledProgram("colmap"); }

// Runs f, which must throw sparsenvs::Error with a one-line message containing `must_mention`.
void ExpectError(const std::function<void()>& f, const std::string& must_mention);

// relative path -> digest of every file below `dir` (empty for a missing folder).
std::map<std::string, std::string> Snapshot(const std::filesystem::path& dir);
void WriteBytes(const std::filesystem::path& path, const std::string& bytes);

}  // namespace sparsenvs::testing

namespace sparsenvs::testing {
// A small forward-facing LLFF scene: n views on a jittered line looking down world -z, images of
// width/factor x height/factor in images_<factor>/ (or images/ for factor 1), hwf of width x height.
// Returns the poses_bounds rows it wrote, as doubles N x 17.
std::vector<std::vector<double>> WriteSyntheticLlffScene(const std::filesystem::path& dir, int n, int width, int height, int factor,
                                                         unsigned seed = 1);

// Photos (640 x 480, PNG, focal 560 px) of a procedural room corner with a box in it, ray-cast from
// `count` known cameras (the first three fixed, any further ones on a ring around them); returns those cameras. Textured planes with multi-scale noise,
// which gives SIFT distinctive corners (the training scenes' smooth sinusoids and checkers do not).
Scene WriteRoomCornerPhotos(const std::filesystem::path& dir, int count);
}  // namespace sparsenvs::testing
