// The infer stage: its feature scale reaches the feature maps and the render; a resolution the
// photos cannot give is refused, the default one is a limit.
#include "pipeline/stages/infer.h"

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

// infer --feature-scale 2: feature maps of the sources enlarged twice (H/4 of 48 x 64), and render
// samples them: its stills equal those of a render that encodes the sources itself at that scale,
// and differ from the scale-1 render.
TEST(InferTest, InfersFeatureScaleReachesTheFeatureMapsAndTheRender) {
  Fixture f;
  const Workspace ws(f.ws);
  RenderStageOptions r;
  r.workspace = f.ws;
  r.render_scale = 1;
  r.path_frames = 0;
  Infer({f.ws, f.ckpt, 32, 1.0});
  RenderStage(r);
  const cv::Mat at_one = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  Infer({f.ws, f.ckpt, 32, 2.0});
  const Checkpoint features = LoadCheckpoint(ws.ModelDir() / "features.ckpt");
  EXPECT_EQ(features.meta["feature_scale"], 2.0);
  for (const auto& [name, map] : features.tensors) {
    EXPECT_EQ(map.size(1), 12) << name;  // 24 * 2 / 4
    EXPECT_EQ(map.size(2), 16) << name;  // 32 * 2 / 4
  }
  RenderStage(r);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["feature_scale"], 2.0);
  const cv::Mat cached = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  fs::remove(ws.ModelDir() / "features.ckpt");
  RenderStage(r);
  const cv::Mat encoded = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  EXPECT_EQ(cv::norm(cached, encoded, cv::NORM_INF), 0);
  EXPECT_GT(cv::norm(cached, at_one, cv::NORM_INF), 0);
  EXPECT_THROW((InferOptions{f.ws, f.ckpt, 32, 5.0}.Check()), Error);
  EXPECT_THROW((InferOptions{f.ws, f.ckpt, 32, 2.0, "jpeg"}.Check()), Error);

  // Working images of 16 x 12 from photos of 32 x 24: "photos" encodes the photos themselves at
  // twice the working size, "working" the working images enlarged.
  Scene s = ReadSceneJson(ws.CamerasPath());
  for (SceneView& v : s.views) v.source_image = ws.ImagePath(v.name);
  const TrainingScene photos = MakeTrainingScene(s, "photos", 32);
  ASSERT_EQ(photos.width(), 32);
  Network network = NetworkFromCheckpoint(LoadCheckpoint(f.ckpt), f.ckpt);
  network->eval();
  for (const char* source : {"photos", "working"}) {
    Infer({f.ws, f.ckpt, 16, 2.0, source});
    const Checkpoint maps = LoadCheckpoint(ws.ModelDir() / "features.ckpt");
    EXPECT_EQ(maps.meta["feature_source"], source);
    const torch::Tensor& map = maps.tensors.at("features/img_001.png");
    EXPECT_EQ(map.size(2), 8);  // 16 * 2 / 4
    const torch::Tensor own = EncodeView(network, photos.views[1], 1);
    const bool same = torch::allclose(map, own, 1e-5, 1e-6);
    EXPECT_EQ(same, std::string(source) == "photos") << source;
  }
}

// The fixture's photos are 32 x 24. The default resolution (504) works at their size; a resolution
// the user gave above it is one error naming a photo, and the workspace keeps what it had.
TEST(InferTest, RefusesAGivenResolutionAboveThePhotosSize) {
  Fixture f;
  const Workspace ws(f.ws);
  const InferOptions defaults{f.ws, f.ckpt};
  Infer(defaults);
  EXPECT_EQ(LoadCheckpoint(ws.FeaturesPath()).meta["size"], json::array({32, 24}));
  // What `run` compares is what the stage recorded, under the same names.
  const json recorded = ws.ReadStage(StageName::kInfer)->params;
  EXPECT_TRUE(RecordMatches(InferRecord::Of(defaults), recorded));
  EXPECT_FALSE(RecordMatches(InferRecord::Of({f.ws, f.ckpt, 256}), recorded));
  const std::string manifest = ReadFile(ws.ManifestPath());
  const std::string features = ReadFile(ws.FeaturesPath());
  InferOptions bigger{f.ws, f.ckpt, 33};
  bigger.resolution_given = true;
  testing::ExpectError([&] { Infer(bigger); }, "img_000.png: --resolution 33 is above the photos' own size (longest side 32 px)");
  EXPECT_EQ(ReadFile(ws.ManifestPath()), manifest);
  EXPECT_EQ(ReadFile(ws.FeaturesPath()), features);
  InferOptions exact{f.ws, f.ckpt, 32};
  exact.resolution_given = true;
  Infer(exact);
  EXPECT_EQ(LoadCheckpoint(ws.FeaturesPath()).meta["size"], json::array({32, 24}));
}

}  // namespace
}  // namespace sparsenvs
