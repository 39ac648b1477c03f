// finetune --method splats through the stages: the fit, its record and check, render drawing every
// still from the kept splats (and again when they change), the viewer page, the 3DGS export, and
// the refusals (no infer, no splats to export).
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/digest.h"
#include "io/workspace.h"
#include "pipeline/common/stage.h"
#include "io/scene.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/stages/finetune_data.h"
#include "pipeline/stages/splat_fit.h"
#include "pipeline/stages/splat_ply.h"
#include "pipeline/stages/stage_inputs.h"
#include "tests/pipeline/stages/workspace_fixture.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

FinetuneOptions SplatFinetune(const std::string& ws, int steps) {
  FinetuneOptions o = fixtures::TinyFinetune(ws, steps);
  o.method = "splats";
  o.splat_pseudo_views = 4;
  return o;
}

TEST(SplatFinetuneTest, KeptSplatsAreWhatRenderDrawsAndExports) {
  fixtures::Fixture f;
  const Workspace ws(f.ws);
  testing::ExpectError([&] { Finetune(SplatFinetune(f.ws, 20)); }, "infer");
  Infer({f.ws, f.ckpt, 32});
  testing::ExpectError([&] { ExportSplats(f.ws, ""); }, "latest.ckpt");
  FinetuneOptions o = SplatFinetune(f.ws, 20);
  o.keep = "finetuned";
  Finetune(o);
  const json params = ws.ReadStage(StageName::kFinetune)->params;
  EXPECT_EQ(params["method"], "splats");
  EXPECT_EQ(params["kept"], "splats");
  EXPECT_EQ(params["check"]["kind"], "leave-one-out");  // eight sources
  EXPECT_EQ(LoadCheckpoint(ws.SplatsPath()).meta["step"], 20);
  EXPECT_TRUE(fs::exists(splats_layout::Viewer(ws.SplatsDir())));
  EXPECT_NE(ReadFile(splats_layout::Log(ws.SplatsDir())).find("\n20,"), std::string::npos);
  // The network is infer's: splats are not fine-tuned weights.
  EXPECT_FALSE(ActiveWeights(ws, "render").finetuned);
  ASSERT_TRUE(ActiveSplats(ws));

  RenderStageOptions r;
  r.workspace = f.ws, r.path_frames = 0;
  RenderStage(r);
  const json stills = json::parse(ReadFile(ws.StillsPath()));
  EXPECT_EQ(stills["splats"], ws.SplatsPath().string());
  EXPECT_EQ(stills["views"][0]["sources"].size(), 0u);
  EXPECT_EQ(ws.ReadStage(StageName::kRender)->params["weights_digest"], DigestFile(ws.SplatsPath()));
  EXPECT_TRUE(StageUpToDate(ws, StageName::kRender, RenderRecord::Of(r, RenderSourceDigest(ws)), nullptr));
  // More steps continue the fit; the splats changed, so render is out of date.
  o.steps = 30;
  Finetune(o);
  EXPECT_EQ(LoadCheckpoint(ws.SplatsPath()).meta["step"], 30);
  EXPECT_FALSE(StageUpToDate(ws, StageName::kRender, RenderRecord::Of(r, RenderSourceDigest(ws)), nullptr));

  const fs::path out = ExportSplats(f.ws, "");
  const Splats exported = ReadSplatPly(out / "point_cloud.ply");
  EXPECT_EQ(exported.position, GetSplatState(LoadCheckpoint(ws.SplatsPath()), "latest").splats.position);

  // Splats the check does not keep hand render back to the network.
  o.keep = "base";
  Finetune(o);
  EXPECT_EQ(ws.ReadStage(StageName::kFinetune)->params["kept"], "base");
  EXPECT_FALSE(ActiveSplats(ws));
  RenderStage(r);
  EXPECT_EQ(json::parse(ReadFile(ws.StillsPath()))["splats"], "");
}

// The fixture's workspace with two sources (the first two train views; the others set aside), each
// photo's held-out patch painted over when `paint`; the splats fitted to it and the check's record.
std::pair<Splats, json> TwoSourceFit(bool paint) {
  cv::theRNG() = cv::RNG(68);  // the fixture's photos are OpenCV's noise: the same photos each time
  fixtures::Fixture f;
  const Workspace ws(f.ws);
  Scene scene = ReadSceneJson(ws.CamerasPath());
  int sources = 0;
  for (SceneView& v : scene.views)
    if (v.split == "train") v.split = sources++ < 2 ? "train" : "val";
  WriteSceneJson(scene, ws.CamerasPath());
  if (paint) {
    int k = 0;
    for (const SceneView& v : scene.views) {
      if (v.split != "train") continue;
      cv::Mat image = cv::imread(ws.ImagePath(v.name).string());
      image(HeldOutPatch(k++, 2, image.cols, image.rows, 0.5)).setTo(cv::Scalar(255, 0, 255));
      cv::imwrite(ws.ImagePath(v.name).string(), image);
    }
  }
  Infer({f.ws, f.ckpt, 32});
  // Patches of half the width and height: each one's rays reach the other photo's patch, so that a
  // fill rendered from the other photo as it is would carry that patch's pixels.
  FinetuneOptions o = SplatFinetune(f.ws, 20);
  o.hold_out = 0.5;
  Finetune(o);
  return {GetSplatState(LoadCheckpoint(ws.SplatsPath()), "latest").splats, ws.ReadStage(StageName::kFinetune)->params};
}

// With two sources there is no view between them to leave out: the check scores each photo's
// held-out patch, and nothing of a patch reaches the splats (the seed, the pseudo-views and the
// loss, its SSIM windows included), so painting the patches over changes no splat by a bit.
TEST(SplatFinetuneTest, WithTwoSourcesTheCheckScoresHeldOutPatchesThatTheFitNeverSaw) {
  const auto [splats, params] = TwoSourceFit(false);
  const json& check = params["check"];
  EXPECT_EQ(check["kind"], "held-out patches");
  ASSERT_EQ(check["views"].size(), 2u);
  // The pooled score is the pixel-weighted mean of the two patches' squared errors.
  double se = 0, pixels = 0;
  for (const json& v : check["views"]) {
    const double m = v["pixels"].get<double>();
    se += m * std::pow(10.0, -v["splats_psnr"].get<double>() / 10), pixels += m;
  }
  EXPECT_NEAR(check["splats_psnr"].get<double>(), -10 * std::log10(se / pixels), 1e-9);
  EXPECT_EQ(params["kept"], check["splats_psnr"].get<double>() >= check["network_psnr"].get<double>() ? "splats" : "base");
  const auto [painted, painted_params] = TwoSourceFit(true);
  ASSERT_EQ(painted.size(), splats.size());
  EXPECT_EQ(painted.position, splats.position);
  EXPECT_EQ(painted.sh, splats.sh);
  EXPECT_EQ(painted.opacity, splats.opacity);
  EXPECT_EQ(painted.log_scale, splats.log_scale);
  // The patches themselves do score differently: they are what the check looks at.
  EXPECT_NE(painted_params["check"]["splats_psnr"], check["splats_psnr"]);
}

TEST(SplatFinetuneTest, BadOptionsAreRefusedBeforeAnythingIsWritten) {
  fixtures::Fixture f;
  Infer({f.ws, f.ckpt, 32});
  const auto before = testing::Snapshot(f.ws);
  FinetuneOptions o = SplatFinetune(f.ws, 0);
  testing::ExpectError([&] { o.Check(); }, "--steps");
  o = SplatFinetune(f.ws, 10);
  o.method = "gaussians";
  testing::ExpectError([&] { o.Check(); }, "--method");
  o = SplatFinetune(f.ws, 10);
  o.splat_pseudo_share = 1;
  testing::ExpectError([&] { o.Check(); }, "--splat-pseudo-share");
  EXPECT_EQ(testing::Snapshot(f.ws), before);
}

}  // namespace
}  // namespace sparsenvs
