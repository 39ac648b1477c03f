// The committed weights under examples/weights/default are what examples/weights/DEFAULT_COMMAND.sh
// and AVERAGE_COMMAND.sh say they are.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>

#include "io/atomic_file.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"
#include "pipeline/train/average.h"
#include "pipeline/train/grow.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

// The experiment checkpoints the default's lineage passed through left the tree, and so did its
// intermediate copies under examples/weights/default/ (the step-20001 run, its average,
// ray_position.ckpt, assembly.ckpt; docs/training.md says where git keeps them). Where one is back
// in its folder, the checks below also compare it tensor for tensor; without it they check what the
// default's header, the command chain and the committed logs record.
const fs::path kExperiments = "examples/weights/experiments";
const fs::path kDefaultDir = "examples/weights/default";

std::optional<Checkpoint> LoadIfPresent(const fs::path& path) {
  if (!fs::exists(path)) return std::nullopt;
  return LoadCheckpoint(path);
}

// examples/weights/AVERAGE_COMMAND.sh wrote averaged.ckpt from the step-20001 run and five branches of it.
void ExpectTheMeanOfTheCheckpointsItNames(const Checkpoint& shipped, const Checkpoint& start) {
  const fs::path root(SPARSENVS_SOURCE_DIR);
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

// Whether `copy` is `branch`'s checkpoint at `step`, trained from `init` (where that copy is in the
// tree: with its network unchanged).
void ExpectLegOfDefaultCommand(const Checkpoint& copy, const std::string& init, const std::string& branch, int step) {
  EXPECT_EQ(copy.meta.at("options").at("init"), init);
  if (const std::optional<Checkpoint> start = LoadIfPresent(fs::path(SPARSENVS_SOURCE_DIR) / init)) {
    EXPECT_EQ(ConfigToJson(copy.config), ConfigToJson(start->config));
  }
  ExpectCopyOfBranch(copy, branch, step);
}

TEST(DefaultWeightsTest, TheDefaultWeightsAreThePixels400ScheduleBranchOfTheAssemblyWeightsAtTheEndOfItsSchedule) {
  // DEFAULT_COMMAND.sh's last leg: 6000 steps from assembly.ckpt with 200 assemblies at 400x400.
  ExpectLegOfDefaultCommand(LoadCheckpoint(LocateWeights(kDefaultCheckpoint)), (kDefaultDir / "assembly.ckpt").string(),
                            "pixels400_schedule", 6000);
}

// The legs of examples/weights/DEFAULT_COMMAND.sh, in order: `leg DIR STEP [COPY]`.
struct Leg {
  std::string dir, copy;
  int step = 0;
};
std::vector<Leg> DefaultCommandLegs() {
  std::ifstream in(fs::path(SPARSENVS_SOURCE_DIR) / "examples/weights/DEFAULT_COMMAND.sh");
  std::vector<Leg> legs;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("leg ", 0) != 0) continue;
    std::istringstream words(line.substr(4));
    Leg leg;
    words >> leg.dir >> leg.step >> leg.copy;
    legs.push_back(leg);
  }
  return legs;
}

TEST(DefaultWeightsTest, EachLegOfTheDefaultCommandTrainsOnFromTheCopyTheLegBeforeMade) {
  const fs::path root(SPARSENVS_SOURCE_DIR);
  const std::vector<Leg> legs = DefaultCommandLegs();
  ASSERT_EQ(legs.size(), 4u);
  EXPECT_EQ(fs::path(legs.back().dir).filename(), "pixels400_schedule");
  EXPECT_EQ(kDefaultDir / legs.back().copy, fs::path(kDefaultCheckpoint)) << "the last leg's copy is the default";
  std::string previous_copy;
  for (const Leg& leg : legs) {
    const std::string command = ReadFile(root / leg.dir / "TRAIN_COMMAND.sh");
    if (!previous_copy.empty()) {
      const std::string init = (kDefaultDir / previous_copy).string();
      EXPECT_NE(command.find(init), std::string::npos) << leg.dir << "/TRAIN_COMMAND.sh does not train on from " << init;
    }
    if (leg.copy.empty()) continue;
    previous_copy = leg.copy;
    // Where the copy is in the tree, it is the leg's checkpoint at its step.
    if (const std::optional<Checkpoint> copy = LoadIfPresent(root / kDefaultDir / leg.copy)) {
      ExpectCopyOfBranch(*copy, fs::path(leg.dir).filename().string(), leg.step);
    }
  }
  // The first leg grows the average with a 6-frequency position code; with the average and the
  // copy back in the tree, their networks say so, and the average is the mean of what it names.
  const std::optional<Checkpoint> averaged = LoadIfPresent(root / kDefaultDir / "averaged.ckpt");
  const std::optional<Checkpoint> ray_position = LoadIfPresent(root / kDefaultDir / "ray_position.ckpt");
  if (averaged && ray_position) {
    Growth growth;
    growth.ray_position_frequencies = 6;
    EXPECT_EQ(ConfigToJson(ray_position->config), ConfigToJson(GrownConfig(averaged->config, growth, "averaged.ckpt")));
  }
  if (const std::optional<Checkpoint> start = LoadIfPresent(root / kDefaultDir / "latest.ckpt"); averaged && start) {
    ExpectTheMeanOfTheCheckpointsItNames(*averaged, *start);
  }
}

}  // namespace
}  // namespace sparsenvs
