// The finetune stage: it needs two views, continues where it stopped, and on three views or fewer
// trains only the colour head unless told.
#include "pipeline/nvs/finetune.h"

#include <gtest/gtest.h>
#include <torch/script.h>
#include <Eigen/Geometry>
#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include "io/atomic_file.h"
#include "io/check.h"
#include "io/scene.h"
#include "io/workspace.h"
#include "pipeline/eval/protocol.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/render_image.h"
#include "pipeline/render/training_data.h"
#include "pipeline/sfm/import.h"
#include "tests/pipeline/nvs/workspace_fixture.h"
#include "tests/pipeline/tiny_weights.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using fixtures::Fixture;
using fixtures::TinyFinetune;

TEST(FinetuneTest, FinetuneNeedsTwoViewsAndContinuesWhereItStopped) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  FinetuneOptions o = TinyFinetune(f.ws, 20);
  Finetune(o);
  const fs::path tuned = fs::path(f.ws) / "model/finetune/latest.ckpt";
  EXPECT_EQ(LoadCheckpoint(tuned).meta["step"], 20);
  o.steps = 30;  // more steps continue the same run
  Finetune(o);
  EXPECT_EQ(LoadCheckpoint(tuned).meta["step"], 30);
  const std::string log = ReadFile(fs::path(f.ws) / "model/finetune/train_log.csv");
  EXPECT_NE(log.find("\n30,"), std::string::npos);
  EXPECT_NE(log.find("\n10,"), std::string::npos);

  // One source view only.
  const Workspace ws(f.ws);
  json scene = json::parse(ReadFile(ws.CamerasPath()));
  json one = scene;
  one["views"] = json::array({scene["views"][1], scene["views"][0]});  // a source and a test view
  WriteFileAtomic(ws.CamerasPath(), one.dump());
  testing::ExpectError([&] { Finetune(o); }, "at least 2");
}

// With three source views each fine-tune target has two sources, render three: only the colour head
// learns unless --learn says otherwise; with more views every module learns.
TEST(FinetuneTest, FinetuneOnThreeViewsLearnsOnlyTheColourHeadUnlessTold) {
  Fixture f;
  const Workspace ws(f.ws);
  json scene = json::parse(ReadFile(ws.CamerasPath()));
  json three = scene;
  three["views"] = json::array({scene["views"][0], scene["views"][1], scene["views"][2], scene["views"][3]});  // a test view, 3 sources
  WriteFileAtomic(ws.CamerasPath(), three.dump());
  Infer({f.ws, f.ckpt, 32});
  FinetuneOptions o = TinyFinetune(f.ws, 10);
  const fs::path tuned = fs::path(f.ws) / "model/finetune/latest.ckpt";
  Finetune(o);
  const Checkpoint base = LoadCheckpoint(f.ckpt), colour = LoadCheckpoint(tuned);
  EXPECT_EQ(colour.meta["options"]["learn"], kColourHead);
  EXPECT_TRUE(torch::equal(base.tensors.at("model/density_mlp.0.weight"), colour.tensors.at("model/density_mlp.0.weight")));
  EXPECT_FALSE(torch::equal(base.tensors.at("model/color_in.weight"), colour.tensors.at("model/color_in.weight")));
  o.learn = "all";  // another setting: the run starts over, every module learning
  Finetune(o);
  const Checkpoint all = LoadCheckpoint(tuned);
  EXPECT_FALSE(all.meta["options"].contains("learn"));
  EXPECT_FALSE(torch::equal(base.tensors.at("model/density_mlp.0.weight"), all.tensors.at("model/density_mlp.0.weight")));
  EXPECT_EQ(ws.ReadStage("finetune")->params.count("learn"), 0u);
  // A misspelt module is refused before the run so far is replaced.
  const auto before = testing::Snapshot(f.ws);
  o.learn = "colour_mlp";
  testing::ExpectError([&] { Finetune(o); }, "no module 'colour_mlp'");
  EXPECT_EQ(testing::Snapshot(f.ws), before);
}

}  // namespace
}  // namespace sparsenvs
