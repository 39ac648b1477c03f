#pragma once
// The subcommand table of the `sparsenvs` binary.
#include <string>
#include <vector>

namespace sparsenvs {

struct Command {
  const char* name;
  const char* brief;    // one line for `sparsenvs help`
  const char* example;  // one typical command line, for the command's --help ("" for help and version)
  // Runs with the arguments after the command name; returns the process exit status.
  int (*run)(const std::vector<std::string>& args);
};

const std::vector<Command>& Commands();
// The example line of the command `name` in the table (Command::example).
const char* CommandExample(const std::string& name);

// Each command's entry point, by domain: sfm_commands.cc, stage_commands.cc, eval_commands.cc,
// train_commands.cc (the table and `help` are in commands.cc).
namespace cli {
int ImportLlffCommand(const std::vector<std::string>& args);
int ImportBlenderCommand(const std::vector<std::string>& args);
int ImportTransformsCommand(const std::vector<std::string>& args);
int ExportCommand(const std::vector<std::string>& args);
int DownscaleCommand(const std::vector<std::string>& args);
int SfmCommand(const std::vector<std::string>& args);
int PrepareCommand(const std::vector<std::string>& args);
int RegisterCommand(const std::vector<std::string>& args);
int NormalizeCommand(const std::vector<std::string>& args);
int PoseErrorCommand(const std::vector<std::string>& args);
int InferCommand(const std::vector<std::string>& args);
int FinetuneCommand(const std::vector<std::string>& args);
int RenderStageCommand(const std::vector<std::string>& args);
int EvalStageCommand(const std::vector<std::string>& args);
int RunPipelineCommand(const std::vector<std::string>& args);
int EvalLlffCommand(const std::vector<std::string>& args);
int EvalBlenderCommand(const std::vector<std::string>& args);
int BenchCommand(const std::vector<std::string>& args);
int BenchSplatsCommand(const std::vector<std::string>& args);
int ModelInfoCommand(const std::vector<std::string>& args);
int TrainCommand(const std::vector<std::string>& args);
int SynthCommand(const std::vector<std::string>& args);
int GrowCommand(const std::vector<std::string>& args);
int AverageCommand(const std::vector<std::string>& args);
}  // namespace cli

}  // namespace sparsenvs
