#pragma once
// How every subcommand runs: its flags parsed into its options struct, --help, the options'
// Check(), the workspace lock for commands on a workspace, and errors as one line with the exit
// status (2: bad usage, 1: bad input or a failed run).
#include <boost/program_options.hpp>
#include <cctype>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <type_traits>
#include <vector>

#include "io/check.h"
#include "io/workspace.h"
#include "pipeline/cli/commands.h"
#include "pipeline/common/stage.h"

namespace sparsenvs::cli {

namespace po = boost::program_options;

constexpr int kUsageError = 2;

// "Usage: sparsenvs NAME --flag FLAG ... [options]", naming the flags the command requires.
inline std::string UsageLine(const std::string& name, const po::options_description& desc) {
  std::string line = "Usage: sparsenvs " + name;
  for (const auto& option : desc.options()) {
    if (!option->semantic()->is_required()) continue;
    std::string value = option->long_name();
    for (char& c : value) c = c == '-' ? '_' : static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    line += " --" + option->long_name() + " " + value + (option->semantic()->max_tokens() > 1 ? "..." : "");
  }
  return line + " [options]";
}

template <typename T, typename = void>
struct HasWorkspace : std::false_type {};
template <typename T>
struct HasWorkspace<T, std::void_t<decltype(std::declval<T>().workspace)>> : std::true_type {};

// Parses `args` into `options` through `bind`, handles --help, runs options.Check(), then `run`.
// User errors become one line on stderr and exit status 1; bad usage exits with 2.
template <typename Options, typename Bind, typename Run>
int RunCommand(const char* name, const std::string& summary, const std::vector<std::string>& args, Bind bind, Run run) {
  Options options;
  po::options_description desc("Options");
  desc.add_options()("help,h", "show this help");
  bind(desc, &options);
  po::variables_map vm;
  try {
    po::store(po::command_line_parser(args).options(desc).run(), vm);
    if (vm.count("help")) {
      std::cout << UsageLine(name, desc) << "\n\n" << summary << "\n\nExample: " << CommandExample(name) << "\n\n" << desc << "\n";
      return 0;
    }
    po::notify(vm);
  } catch (const po::error& e) {
    std::cerr << "sparsenvs " << name << ": " << e.what() << " (see sparsenvs " << name << " --help)\n";
    return kUsageError;
  }
  try {
    options.Check();
  } catch (const Error& e) {
    std::cerr << "sparsenvs " << name << ": " << e.what() << " (see sparsenvs " << name << " --help)\n";
    return kUsageError;
  }
  try {
    // Commands on a workspace hold its lock for their whole run.
    std::optional<WorkspaceLock> lock;
    if constexpr (HasWorkspace<Options>::value) lock.emplace(Workspace(options.workspace));
    run(options);
  } catch (const Error& e) {
    std::cerr << "sparsenvs " << name << ": error: " << e.what() << "\n";
    return 1;
  } catch (const std::filesystem::filesystem_error& e) {
    std::cerr << "sparsenvs " << name << ": error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

}  // namespace sparsenvs::cli
