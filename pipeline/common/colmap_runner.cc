#include "pipeline/common/colmap_runner.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <regex>

#include "io/atomic_file.h"
#include "io/check.h"

extern char** environ;

namespace sparsenvs {
namespace fs = std::filesystem;

ProcessResult RunProcess(const std::vector<std::string>& argv, const fs::path& log) {
  fs::create_directories(log.parent_path());
  std::string command_line;
  for (const std::string& a : argv) command_line += (command_line.empty() ? "" : " ") + a;
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw Error(Msg() << log.string() << ": cannot create log file (" << std::strerror(errno) << ")");
  const std::string header = "$ " + command_line + "\n";
  if (::write(fd, header.data(), header.size()) < 0) {}  // best effort
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, fd, STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&actions, fd, STDERR_FILENO);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const auto start = std::chrono::steady_clock::now();
  pid_t pid = 0;
  const int spawned = posix_spawnp(&pid, args[0], &actions, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  ::close(fd);
  if (spawned != 0) throw Error(Msg() << argv[0] << ": cannot start (" << std::strerror(spawned) << "); is it installed? (bash scripts/setup.sh)");
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  ProcessResult result;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  result.exit_status = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return result;
}

ProcessResult RunColmap(const std::string& step, const std::vector<std::string>& flags, const fs::path& log) {
  ::setenv("QT_QPA_PLATFORM", "offscreen", 0);
  std::vector<std::string> argv = {"colmap", step};
  argv.insert(argv.end(), flags.begin(), flags.end());
  const ProcessResult result = RunProcess(argv, log);
  if (result.exit_status != 0)
    throw Error(Msg() << "colmap " << step << " failed with exit status " << result.exit_status << "; see " << log.string());
  return result;
}

std::string ColmapVersion() {
  std::string path = (fs::temp_directory_path() / "sparsenvs-colmap-version-XXXXXX").string();
  const int fd = ::mkstemp(path.data());
  if (fd < 0) throw Error("cannot create a temporary file");
  ::close(fd);
  RunProcess({"colmap", "help"}, path);
  const std::string text = ReadFile(path);
  ::unlink(path.c_str());
  std::smatch match;
  if (!std::regex_search(text, match, std::regex("COLMAP ([0-9][0-9.]*)"))) throw Error("cannot tell the COLMAP version from `colmap help`");
  return match[1];
}

}  // namespace sparsenvs
