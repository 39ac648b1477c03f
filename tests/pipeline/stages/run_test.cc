// `run` and the stages' bookkeeping: up-to-date stages are skipped, a changed option reruns its
// stage and every later one, missing inputs name the command to run first.
#include "pipeline/stages/run.h"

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

TEST(RunTest, RunSkipsWhatIsUpToDateAndRerunsWhatAnOptionChanged) {
  Fixture f;
  RunOptions o;
  o.workspace = f.ws;
  o.infer.checkpoint = f.ckpt;
  o.infer.resolution = 32;
  o.render.path_frames = 0;
  RunPipeline(o);
  const Workspace ws(f.ws);
  const std::string infer_done = ws.ReadStage("infer")->finished_at;
  const auto after_first = testing::Snapshot(f.ws);
  ::testing::internal::CaptureStdout();
  RunPipeline(o);
  EXPECT_NE(::testing::internal::GetCapturedStdout().find("nothing to do"), std::string::npos);
  EXPECT_EQ(testing::Snapshot(f.ws), after_first);
  o.render.render_scale = 0.5;  // a render option: render and eval run again, infer does not
  ::testing::internal::CaptureStdout();
  RunPipeline(o);
  const std::string rendered = ::testing::internal::GetCapturedStdout();
  EXPECT_NE(rendered.find("run: infer is up to date\nrun: render\n"), std::string::npos) << rendered;
  EXPECT_NE(rendered.find("run: eval\n"), std::string::npos) << rendered;
  EXPECT_EQ(ws.ReadStage("infer")->finished_at, infer_done);
  EXPECT_EQ(ws.ReadStage("render")->params["render_scale"], 0.5);
  o.infer.feature_scale = 1.5;  // an infer option: infer and every later stage run again
  RunPipeline(o);
  EXPECT_EQ(ws.ReadStage("infer")->params["feature_scale"], 1.5);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["feature_scale"], 1.5);
  // --mirror-average is a render option, both ways; a render recorded without it counts as off.
  const std::string infer_now = ws.ReadStage("infer")->finished_at;
  o.render.mirror_average = true;
  RunPipeline(o);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["mirror_average"], true);
  EXPECT_EQ(json::parse(ReadFile(ws.MetricsDir() / "metrics.json"))["mirror_average"], true);
  EXPECT_EQ(ws.ReadStage("infer")->finished_at, infer_now);
  o.render.mirror_average = false;
  RunPipeline(o);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["mirror_average"], false);
  EXPECT_FALSE(ws.ReadStage("render")->params.contains("mirror_average"));
  ::testing::internal::CaptureStdout();
  RunPipeline(o);
  EXPECT_NE(::testing::internal::GetCapturedStdout().find("nothing to do"), std::string::npos);
  // A removed output is noticed.
  fs::remove(ws.MetricsDir() / "metrics.json");
  RunPipeline(o);
  EXPECT_TRUE(fs::exists(ws.MetricsDir() / "metrics.json"));
}

// Runs the rest of a scope in another working directory.
class InDirectory {
 public:
  explicit InDirectory(const fs::path& dir) : before_(fs::current_path()) { fs::current_path(dir); }
  ~InDirectory() { fs::current_path(before_); }

 private:
  fs::path before_;
};

TEST(RunTest, StagesAskedForBeforeTheirInputsSayWhatToRunFirst) {
  Fixture f;
  const auto before = testing::Snapshot(f.ws);
  RenderStageOptions r;
  r.workspace = f.ws;
  testing::ExpectError([&] { RenderStage(r); }, "sparsenvs infer");
  testing::ExpectError([&] { EvalStage({f.ws, ""}); }, "sparsenvs render");
  testing::ExpectError([&] { Finetune({f.ws}); }, "sparsenvs infer");
  EXPECT_EQ(testing::Snapshot(f.ws), before);
  // Weights of another format version.
  std::string bytes = ReadFile(f.ckpt);
  const size_t at = bytes.find("\"version\":1");
  ASSERT_NE(at, std::string::npos);
  bytes[at + 10] = '7';
  testing::WriteBytes(f.dir / "future.ckpt", bytes);
  testing::ExpectError([&] { Infer({f.ws, (f.dir / "future.ckpt").string(), 32}); }, "future.ckpt");
  EXPECT_EQ(testing::Snapshot(f.ws), before);
  testing::ExpectError([&] { Infer({(f.dir / "nowhere").string(), f.ckpt, 32}); }, "scene");
}

// infer given weights by a relative path: the stages after it, run from another directory, still
// find them; `run` from the first directory finds the workspace up to date; the default weights are
// found from any directory.
TEST(RunTest, StagesAfterInferFindItsWeightsFromAnyDirectory) {
  Fixture f;
  {
    InDirectory in(f.dir.path());
    Infer({f.ws, "tiny.ckpt", 32});
  }
  const Workspace ws(f.ws);
  EXPECT_EQ(ws.ReadStage("infer")->params["checkpoint"], "tiny.ckpt");
  EXPECT_EQ(fs::path(ws.ReadStage("infer")->params["weights_path"].get<std::string>()), fs::absolute(f.ckpt).lexically_normal());
  {
    InDirectory in(f.dir / "scene");
    ASSERT_FALSE(fs::exists("tiny.ckpt"));
    FinetuneOptions t = TinyFinetune(f.ws, 10);
    EXPECT_NO_THROW(Finetune(t));
    EXPECT_EQ(fs::path(ws.ReadStage("finetune")->params["base"].get<std::string>()), fs::absolute(f.ckpt).lexically_normal());
    RenderStageOptions r;
    r.workspace = f.ws;
    r.path_frames = 0;
    EXPECT_NO_THROW(RenderStage(r));
    EXPECT_TRUE(fs::exists(ws.RendersDir() / "views/img_008.png"));
    const std::string located = LocateWeights(kDefaultCheckpoint);
    EXPECT_TRUE(fs::path(located).is_absolute()) << located;
    EXPECT_TRUE(fs::exists(located)) << located;
    EXPECT_EQ(LocateWeights("tiny.ckpt"), "tiny.ckpt");  // not found: as given, for the caller's error
  }
  InDirectory in(f.dir.path());
  RunOptions o;
  o.workspace = f.ws;
  o.infer.checkpoint = "tiny.ckpt";
  o.infer.resolution = 32;
  o.render.path_frames = 0;
  ::testing::internal::CaptureStdout();
  RunPipeline(o);
  const std::string out = ::testing::internal::GetCapturedStdout();
  EXPECT_NE(out.find("run: infer is up to date"), std::string::npos) << out;
}

}  // namespace
}  // namespace sparsenvs
