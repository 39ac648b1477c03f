#pragma once
// The subcommand table of the `sparsenvs` binary.
#include <string>
#include <vector>

namespace sparsenvs {

struct Command {
  const char* name;
  const char* brief;  // one line for `sparsenvs help`
  // Runs with the arguments after the command name; returns the process exit status.
  int (*run)(const std::vector<std::string>& args);
};

const std::vector<Command>& Commands();

}  // namespace sparsenvs
