// The committed weights under examples/weights/default are what examples/weights/DEFAULT_COMMAND.sh
// and AVERAGE_COMMAND.sh say they are.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <optional>
#include <string>

#include "pipeline/eval/protocol.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/train/average.h"
#include "pipeline/train/grow.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

// The experiment checkpoints the default's lineage passed through left the tree (docs/experiments.md
// says where git keeps them). Where one is back in its folder, the checks below also compare it
// tensor for tensor; without it they check what the shipped files' headers record.
const fs::path kExperiments = "examples/weights/experiments";

std::optional<Checkpoint> LoadIfPresent(const fs::path& path) {
  if (!fs::exists(path)) return std::nullopt;
  return LoadCheckpoint(path);
}

TEST(DefaultWeightsTest, TheShippedAverageIsTheMeanOfTheCheckpointsItNames) {
  // examples/weights/AVERAGE_COMMAND.sh wrote it from the step-20001 run and five branches of it.
  const fs::path root(SPARSENVS_SOURCE_DIR);
  const Checkpoint shipped = LoadCheckpoint(root / "examples/weights/default/averaged.ckpt");
  const Checkpoint start = LoadCheckpoint(root / "examples/weights/default/latest.ckpt");
  const nlohmann::json& from = shipped.meta.at("averaged_from");
  ASSERT_GE(from.size(), 2u);
  EXPECT_EQ(from[0].at("file"), "examples/weights/default/latest.ckpt");
  EXPECT_EQ(from[0].at("step"), start.meta.value("step", 0)) << "latest.ckpt has trained on since it was averaged";
  EXPECT_EQ(ConfigToJson(shipped.config), ConfigToJson(start.config));
  std::vector<Checkpoint> inputs;
  std::vector<std::string> files;
  for (const nlohmann::json& input : from) {
    files.push_back(input.at("file"));
    EXPECT_DOUBLE_EQ(input.at("weight").get<double>(), 1.0 / from.size()) << "the command averages alike";
    if (files.size() > 1) {
      EXPECT_EQ(fs::path(files.back()).parent_path().parent_path(), kExperiments) << files.back();
    }
    std::optional<Checkpoint> input_file = LoadIfPresent(root / files.back());
    if (!input_file) continue;
    EXPECT_EQ(input_file->meta.value("step", 0), input.at("step").get<int>()) << files.back() << " has trained on since";
    inputs.push_back(std::move(*input_file));
  }
  // Every input's mean differs from the first input: the average moved the weights.
  int moved = 0;
  for (const auto& [name, tensor] : start.tensors)
    if (name.rfind("model/", 0) == 0 && !torch::equal(tensor, shipped.tensors.at(name))) ++moved;
  EXPECT_GT(moved, 20);
  if (inputs.size() < from.size()) return;  // the branch files are not here to recompute the mean
  const Checkpoint again = AverageCheckpoints(inputs, files);
  EXPECT_EQ(again.meta, shipped.meta);
  ASSERT_EQ(again.tensors.size(), shipped.tensors.size());
  for (const auto& [name, tensor] : again.tensors) EXPECT_TRUE(torch::equal(tensor, shipped.tensors.at(name))) << name;
}

// Whether `copy` is what `branch`'s run recorded at `step`: its step, and where the branch's
// checkpoint is still in the tree, the same tensors.
void ExpectCopyOfBranch(const Checkpoint& copy, const std::string& branch, int step) {
  EXPECT_EQ(copy.meta.value("step", 0), step);
  // The branch's committed log ends at that step, after the seconds the copy's header records.
  std::ifstream log(fs::path(SPARSENVS_SOURCE_DIR) / kExperiments / branch / "train_log.csv");
  std::string line, last;
  while (std::getline(log, line))
    if (!line.empty()) last = line;
  ASSERT_EQ(std::count(last.begin(), last.end(), ','), 4) << branch << "/train_log.csv: " << last;
  EXPECT_EQ(std::stoi(last.substr(0, last.find(','))), step) << branch << " has trained on since";
  // The checkpoint is written after the step's log row and its validation: seconds later, not minutes.
  const double logged = std::stod(last.substr(last.rfind(',') + 1)), saved = copy.meta.at("seconds").get<double>();
  EXPECT_GE(saved, logged - 0.05) << branch;
  EXPECT_LT(saved, logged + 60) << branch;
  const std::optional<Checkpoint> from = LoadIfPresent(fs::path(SPARSENVS_SOURCE_DIR) / kExperiments / branch / "latest.ckpt");
  if (!from) return;
  ASSERT_EQ(from->meta.value("step", 0), step) << branch << " has trained on since; rerun DEFAULT_COMMAND.sh from a copy";
  EXPECT_EQ(ConfigToJson(from->config), ConfigToJson(copy.config));
  ASSERT_EQ(from->tensors.size(), copy.tensors.size());
  for (const auto& [name, tensor] : from->tensors) EXPECT_TRUE(torch::equal(tensor, copy.tensors.at(name))) << name;
}

TEST(DefaultWeightsTest, TheRayPositionWeightsAreTheirBranchOfTheAverageAtItsStep) {
  // examples/weights/DEFAULT_COMMAND.sh: the averaged weights grown with a 6-frequency position code,
  // trained 6005 steps by one branch, on to 16000 by a copy of it, and copied.
  const fs::path root(SPARSENVS_SOURCE_DIR);
  const Checkpoint ray_position = LoadCheckpoint(root / "examples/weights/default/ray_position.ckpt");
  const Checkpoint averaged = LoadCheckpoint(root / "examples/weights/default/averaged.ckpt");
  Growth growth;
  growth.ray_position_frequencies = 6;
  EXPECT_EQ(ConfigToJson(ray_position.config), ConfigToJson(GrownConfig(averaged.config, growth, "averaged.ckpt")));
  ExpectCopyOfBranch(ray_position, "ray_position_long", 16000);
}

// Whether `copy` is `branch`'s checkpoint at `step`, trained from `init` with its network unchanged.
void ExpectLegOfDefaultCommand(const fs::path& copy, const std::string& init, const std::string& branch, int step) {
  const fs::path root(SPARSENVS_SOURCE_DIR);
  const Checkpoint shipped = LoadCheckpoint(root / copy);
  EXPECT_EQ(ConfigToJson(shipped.config), ConfigToJson(LoadCheckpoint(root / init).config));
  EXPECT_EQ(shipped.meta.at("options").at("init"), init);
  ExpectCopyOfBranch(shipped, branch, step);
}

TEST(DefaultWeightsTest, TheAssemblyWeightsAreTheirBranchOfTheRayPositionWeightsAtTheEndOfItsSchedule) {
  // DEFAULT_COMMAND.sh's third leg: 6000 steps from ray_position.ckpt with 60 assemblies.
  ExpectLegOfDefaultCommand("examples/weights/default/assembly.ckpt", "examples/weights/default/ray_position.ckpt",
                            "assembly", 6000);
}

TEST(DefaultWeightsTest, TheDefaultWeightsAreThePixels400ScheduleBranchOfTheAssemblyWeightsAtTheEndOfItsSchedule) {
  // DEFAULT_COMMAND.sh's last leg: 6000 steps from assembly.ckpt with 200 assemblies at 400x400.
  ExpectLegOfDefaultCommand(kDefaultCheckpoint, "examples/weights/default/assembly.ckpt", "pixels400_schedule", 6000);
}

}  // namespace
}  // namespace sparsenvs
