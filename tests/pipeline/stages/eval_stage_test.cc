// infer, render and eval write every artifact, scored by a PSNR written out from its definition;
// LPIPS weights get both images as RGB in [-1, 1].
#include "pipeline/stages/eval_stage.h"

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
using fixtures::ReferencePsnr;

TEST(EvalStageTest, InferRenderEvalWriteEveryArtifact) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  RenderStageOptions r;
  r.workspace = f.ws;
  r.render_scale = 1;
  r.path_frames = 3;
  r.path_size = 32;
  RenderStage(r);
  EvalStage({f.ws, ""});
  const Workspace ws(f.ws);
  for (const char* p : {"model/features.ckpt", "renders/views/img_000.png", "renders/views/img_008_depth.png", "renders/path/002.png",
                        "renders/stills.json", "metrics/metrics.json", "metrics/per_view.csv", "metrics/report.html",
                        "metrics/views/img_008_error.png"})
    EXPECT_TRUE(fs::exists(ws.root() / p)) << p;
  if (testing::HaveProgram("ffmpeg")) {
    EXPECT_TRUE(fs::exists(ws.root() / "renders/path.mp4"));
  }
  const json metrics = json::parse(ReadFile(ws.MetricsDir() / "metrics.json"));
  EXPECT_EQ(metrics["targets"], "holdout");
  EXPECT_EQ(metrics["views"], 2);
  const cv::Mat render = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  EXPECT_EQ(render.cols, 32);
  EXPECT_EQ(render.rows, 24);
  // The metric agrees with PSNR computed here from the written PNGs (8-bit quantisation aside).
  const double reference = ReferencePsnr(ws.RendersDir() / "views/img_008.png", ws.MetricsDir() / "views/img_008_truth.png");
  EXPECT_NEAR(metrics["per_view"][1]["psnr"].get<double>(), reference, 0.05);
  const std::string html = ReadFile(ws.MetricsDir() / "report.html");
  EXPECT_NE(html.find("../renders/views/img_008.png"), std::string::npos);
  EXPECT_NE(html.find("views/img_008_error.png"), std::string::npos);
  // The depth map's caption gives the depths its colour scale spans, as the stills record them.
  const json view = json::parse(ReadFile(ws.RendersDir() / "stills.json"))["views"][1];
  EXPECT_LT(view["near"].get<double>(), view["far"].get<double>());
  char caption[128];
  std::snprintf(caption, sizeof(caption), "depth: red at %.3g, blue at %.3g", view["near"].get<double>(), view["far"].get<double>());
  EXPECT_NE(html.find(caption), std::string::npos) << caption;
  // The report names the source photos and links every file the render wrote.
  EXPECT_NE(html.find("<h2>Source photos</h2>"), std::string::npos);
  EXPECT_NE(html.find("src=\"../images/img_001.png\""), std::string::npos);
  EXPECT_EQ(html.find("src=\"../images/img_000.png\""), std::string::npos) << "a held-out photo is not a source";
  for (const auto& e : fs::recursive_directory_iterator(ws.RendersDir()))
    if (e.is_regular_file()) {
      const std::string link = "<a href=\"../" + ws.Relative(e.path()) + "\">";
      EXPECT_NE(html.find(link), std::string::npos) << link;
    }

  // A stills.json whose fields are of the wrong kind is refused naming it, the metrics kept.
  const std::string stills = ReadFile(ws.StillsPath());
  const auto before = testing::Snapshot(ws.MetricsDir());
  for (const auto& [field, value] : std::vector<std::pair<std::string, json>>{{"weights", 5}, {"render_scale", "half"}, {"views", {{{"name", 3}}}}}) {
    json damaged = json::parse(stills);
    damaged[field] = value;
    WriteFileAtomic(ws.StillsPath(), damaged.dump());
    testing::ExpectError([&] { EvalStage({f.ws, ""}); }, "stills.json");
    EXPECT_EQ(testing::Snapshot(ws.MetricsDir()), before) << field;
  }
}

// LPIPS itself needs weights we cannot download; what the project owns is the plumbing: a
// TorchScript module given the render and the truth as RGB [1,3,H,W] in [-1,1], its mean reported.
// Two stand-in modules whose values are computed here from the PNGs check scaling, order and layout.
TEST(EvalStageTest, LpipsWeightsGetBothImagesAsRgbInMinusOneToOne) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  RenderStageOptions r;
  r.workspace = f.ws;
  r.render_scale = 1;
  r.path_frames = 0;
  RenderStage(r);
  const Workspace ws(f.ws);
  auto save_module = [&](const std::string& name, const std::string& forward) {
    torch::jit::Module m(name);
    m.define(forward);
    const std::string path = (f.dir / (name + ".pt")).string();
    m.save(path);
    return path;
  };
  // 1: the red channel's mean difference, a - b (render first).
  EvalStage({f.ws, save_module("red", "def forward(self, a, b):\n  return (a[:, 0] - b[:, 0]).mean()\n")});
  json metrics = json::parse(ReadFile(ws.MetricsDir() / "metrics.json"));
  const cv::Mat render = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  const cv::Mat truth = cv::imread((ws.MetricsDir() / "views/img_008_truth.png").string());
  double red = 0, squared = 0;
  for (int y = 0; y < render.rows; ++y)
    for (int x = 0; x < render.cols; ++x) {
      const cv::Vec3b a = render.at<cv::Vec3b>(y, x), b = truth.at<cv::Vec3b>(y, x);  // BGR
      red += 2.0 * (a[2] - b[2]) / 255.0;
      for (int c = 0; c < 3; ++c) squared += std::pow(2.0 * (a[c] - b[c]) / 255.0, 2);
    }
  const int pixels = render.rows * render.cols;
  EXPECT_NEAR(metrics["per_view"][1]["lpips"].get<double>(), red / pixels, 1e-5);
  // 2: mean squared difference over [N,C,H,W] reduced to one value per image, as LPIPS returns.
  EvalStage({f.ws, save_module("mse", "def forward(self, a, b):\n  return ((a - b) ** 2).mean([1, 2, 3])\n")});
  metrics = json::parse(ReadFile(ws.MetricsDir() / "metrics.json"));
  EXPECT_NEAR(metrics["per_view"][1]["lpips"].get<double>(), squared / (3 * pixels), 1e-5);
  EXPECT_NE(ReadFile(ws.MetricsDir() / "per_view.csv").find(",lpips,"), std::string::npos);
  // A module that cannot take two images, and a file that is no module: one line naming the file.
  const std::string before = ReadFile(ws.MetricsDir() / "metrics.json");
  const std::string one_input = save_module("one", "def forward(self, a):\n  return a.mean()\n");
  testing::ExpectError([&] { EvalStage({f.ws, one_input}); }, one_input);
  testing::WriteBytes(f.dir / "junk.pt", "not a zip archive");
  testing::ExpectError([&] { EvalStage({f.ws, (f.dir / "junk.pt").string()}); }, "junk.pt");
  EXPECT_EQ(ReadFile(ws.MetricsDir() / "metrics.json"), before);
}

}  // namespace
}  // namespace sparsenvs
