#pragma once
// Runs COLMAP's command-line steps, each with its full output in a log file.
#include <filesystem>
#include <string>
#include <vector>

namespace sparsenvs {

struct ProcessResult {
  int exit_status = -1;  // 128 + signal when killed
  double seconds = 0;
};

// Runs argv[0] (looked up in PATH) with stdout and stderr appended to `log` (created, with the
// command line as its first line). Throws sparsenvs::Error when the program cannot be started.
ProcessResult RunProcess(const std::vector<std::string>& argv, const std::filesystem::path& log);

// "colmap <step> --flag value ..." with QT_QPA_PLATFORM=offscreen. A non-zero exit becomes a
// sparsenvs::Error that names the step and points at the log.
ProcessResult RunColmap(const std::string& step, const std::vector<std::string>& flags, const std::filesystem::path& log);
// "3.8" for COLMAP 3.8; throws when colmap is not installed.
std::string ColmapVersion();

}  // namespace sparsenvs
