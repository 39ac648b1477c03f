// `run` and the single-stage commands, given the same flags, write the same stage records, and
// `run` then finds the single stages' work up to date: the up-to-date check and the stages share
// one record per stage, so they cannot drift apart.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "io/workspace.h"
#include "tests/pipeline/tiny_weights.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using testing::RunCli;

std::vector<std::string> Joined(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

// What a rerun of the same stage resolves differently: the seconds it took, the held-out check's
// scores (threads may sum in another order), and so the fine-tuned weights' digest.
json Comparable(json params) {
  for (const char* key : {"seconds_per_1k_steps", "held_out_check", "weights_digest"}) params.erase(key);
  return params;
}

TEST(RunRecordsTest, RunAndTheSingleStageCommandsWriteTheSameRecordForTheSameFlags) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 10, 256, 192, 8);  // 32 x 24
  const std::string ckpt = testing::SaveTinyCheckpoint((dir / "tiny.ckpt").string());
  const std::string chained = (dir / "chained").string(), single = (dir / "single").string();
  for (const std::string& ws : {chained, single})
    ASSERT_EQ(RunCli({"import-llff", "--scene", (dir / "scene").string(), "--factor", "8", "--workspace", ws}).status, 0);

  // Every group away from its defaults where the tiny scene allows.
  const std::vector<std::string> infer = {"--checkpoint", ckpt, "--resolution", "32", "--feature-scale", "1.5"};
  const std::vector<std::string> render = {"--render-scale", "0.5", "--termination", "0", "--coarse-samples", "8", "--fine-samples", "4",
                                           "--surface-samples", "0", "--path-size", "16", "--path", "orbit", "--depth-format", "npy",
                                           "--mirror-average"};
  const std::vector<std::string> frames = {"--path-frames", "2"};
  for (const auto& args : {Joined({"infer", "--workspace", single}, infer), std::vector<std::string>{"finetune", "--workspace", single, "--steps", "10"},
                           Joined(Joined({"render", "--workspace", single}, render), frames), std::vector<std::string>{"eval", "--workspace", single}}) {
    const auto r = RunCli(args);
    ASSERT_EQ(r.status, 0) << args.front() << ": " << r.err;
  }
  const std::vector<std::string> run = Joined(Joined({"run", "--finetune", "10"}, infer), render);
  const auto ran = RunCli(Joined(Joined(run, frames), {"--workspace", chained}));
  ASSERT_EQ(ran.status, 0) << ran.err;

  const Workspace a(chained), b(single);
  for (const char* stage : {"infer", "finetune", "render", "eval"}) {
    ASSERT_TRUE(a.ReadStage(stage) && b.ReadStage(stage)) << stage;
    EXPECT_EQ(Comparable(a.ReadStage(stage)->params), Comparable(b.ReadStage(stage)->params)) << stage;
  }
  EXPECT_EQ(b.ReadStage("render")->params.value("depth_format", ""), "npy");  // the flags reached the stage

  // Run on the single stages' workspace: nothing to do; one render flag changed: render and eval again.
  const auto again = RunCli(Joined(Joined(run, frames), {"--workspace", single}));
  ASSERT_EQ(again.status, 0) << again.err;
  EXPECT_NE(again.out.find("nothing to do"), std::string::npos) << again.out;
  const auto changed = RunCli(Joined(run, {"--workspace", single, "--path-frames", "3"}));
  ASSERT_EQ(changed.status, 0) << changed.err;
  EXPECT_NE(changed.out.find("run: finetune is up to date"), std::string::npos) << changed.out;
  EXPECT_NE(changed.out.find("run: render\n"), std::string::npos) << changed.out;
  EXPECT_NE(changed.out.find("run: eval\n"), std::string::npos) << changed.out;
}

}  // namespace
}  // namespace sparsenvs
