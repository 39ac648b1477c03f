// The finetune stage: it needs two views, continues where it stopped, on three views or fewer
// trains only the colour head unless told, and hands on the fine-tuned weights only when they
// render the held-out patches no worse than the base weights.
#include "pipeline/stages/finetune.h"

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
#include "pipeline/common/stage.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/render_image.h"
#include "pipeline/render/training_data.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"
#include "pipeline/sfm/import.h"
#include "tests/pipeline/stages/workspace_fixture.h"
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
  // What `run` compares is what the stage recorded, under the same names.
  const json recorded = Workspace(f.ws).ReadStage(StageName::kFinetune)->params;
  EXPECT_TRUE(RecordMatches(FinetuneRecord::Of(o), recorded));
  EXPECT_EQ(ReadRecord<FinetuneRecord>(recorded).unseen.rays, o.unseen_rays);
  EXPECT_TRUE(StageUpToDate(Workspace(f.ws), StageName::kFinetune, FinetuneRecord::Of(o), nullptr));
  o.hold_out = 0.2;
  EXPECT_FALSE(StageUpToDate(Workspace(f.ws), StageName::kFinetune, FinetuneRecord::Of(o), nullptr));
  o.hold_out = FinetuneOptions().hold_out;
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

// Weights spoilt by a far too large learning rate render the held-out patches worse, and weights
// gone NaN render nothing: either way the record keeps the base weights and later stages use them;
// --keep finetuned overrides the check.
TEST(FinetuneTest, AFineTuneThatScoresLowerOnTheHeldOutPatchesHandsOnTheBaseWeights) {
  for (const double lr : {0.1, 10.0}) {
    Fixture f;
    Infer({f.ws, f.ckpt, 32});
    const Workspace ws(f.ws);
    FinetuneOptions o = TinyFinetune(f.ws, 20);
    o.learn = "all";
    o.lr = lr;
    Finetune(o);
    const StageRecord record = *ws.ReadStage("finetune");
    const json table = record.params.at("held_out_check");
    ASSERT_EQ(table.size(), 9u);  // the 8 source views and "all"
    EXPECT_EQ(table.back()["view"], "all");
    const json& tuned = table.back()["finetuned_psnr"];  // null where NaN
    EXPECT_TRUE(tuned.is_null() || tuned.get<double>() < table.back()["base_psnr"].get<double>()) << table.back().dump();
    EXPECT_EQ(record.params.at("kept"), "base") << lr;
    EXPECT_NE(record.message.find("kept the base weights"), std::string::npos) << record.message;
    const Weights used = ActiveWeights(ws, "render");
    EXPECT_FALSE(used.finetuned);
    EXPECT_EQ(fs::canonical(used.path), fs::canonical(f.ckpt));
    if (lr < 1) {  // the report shows the check: the message and a row per view
      RenderStageOptions r;
      r.workspace = f.ws;
      r.path_frames = 0;
      RenderStage(r);
      EvalStage({f.ws, ""});
      const std::string html = ReadFile(ws.ReportPath());
      EXPECT_NE(html.find("kept the base weights"), std::string::npos);
      EXPECT_NE(html.find("<td>all</td>"), std::string::npos);
      EXPECT_NE(html.find("<td>" + table[0]["view"].get<std::string>() + "</td>"), std::string::npos);
    }
    o.keep = "finetuned";  // the same run (no step left to take), its weights handed on
    Finetune(o);
    EXPECT_EQ(ws.ReadStage("finetune")->params.at("kept"), "finetuned");
    EXPECT_TRUE(ActiveWeights(ws, "render").finetuned);
    EXPECT_EQ(LoadCheckpoint(ws.FinetunedWeightsPath()).meta["step"], 20);
  }
}

// An imported scene has no sfm points: the fine-tune says so and trains without them; with a
// patch side of 0 nothing is held out and there is no check.
TEST(FinetuneTest, WithoutPointsOrPatchTheFineTuneFallsBackAndSaysSo) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  const Workspace ws(f.ws);
  FinetuneOptions o = TinyFinetune(f.ws, 10);
  o.hold_out = 0;
  ::testing::internal::CaptureStderr();
  Finetune(o);
  const std::string err = ::testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("no sfm model"), std::string::npos) << err;
  const StageRecord record = *ws.ReadStage("finetune");
  EXPECT_EQ(record.params.at("depth").at("rays"), 0);
  EXPECT_EQ(record.params.count("held_out_check"), 0u);
  EXPECT_EQ(record.params.at("kept"), "finetuned");
  EXPECT_TRUE(ActiveWeights(ws, "render").finetuned);
  o.hold_out = 0.7;
  testing::ExpectError([&] { o.Check(); }, "--hold-out");
  o.hold_out = 0.25;
  o.keep = "latest";
  testing::ExpectError([&] { o.Check(); }, "--keep");
}

}  // namespace
}  // namespace sparsenvs
