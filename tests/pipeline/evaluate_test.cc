// The evaluation protocol on a generated LLFF scene: which views, which sources, what is written.
#include "pipeline/evaluate.h"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "pipeline/checkpoint.h"
#include "pipeline/metrics.h"
#include "pipeline/protocol.h"
#include "tests/pipeline/tiny_weights.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

TEST(EvaluateTest, LlffProtocolRendersEveryEighthViewFromItsThreeNearest) {
  testing::TempDir dir;
  const auto rows = testing::WriteSyntheticLlffScene(dir / "scene", 10, 256, 192, 8);  // images_8: 32 x 24
  NetworkConfig c;
  c.enc_channels_1 = 8, c.enc_channels_2 = 8, c.enc_channels_3 = 8, c.enc_channels_4 = 16;
  c.feature_transformer_layers = 1, c.feature_transformer_heads = 2, c.feature_dim = 8;
  c.fusion_dim = 8, c.fusion_layers = 1, c.fusion_heads = 2, c.ray_heads = 2;
  c.density_hidden = 8, c.color_hidden = 8, c.coarse_samples = 6, c.fine_samples = 4;
  Network network(c);
  Checkpoint checkpoint;
  PutWeights(network, &checkpoint);
  SaveCheckpoint(checkpoint, dir / "tiny.ckpt");

  EvalOptions o;
  o.scene = (dir / "scene").string();
  o.protocol = "llff";
  o.checkpoint = (dir / "tiny.ckpt").string();
  o.out = (dir / "eval").string();
  const EvalSummary s = Evaluate(o);
  EXPECT_EQ(s.views, 2);  // img_000 and img_008
  EXPECT_TRUE(std::isfinite(s.psnr));
  const auto metrics = nlohmann::json::parse(ReadFile(dir / "eval/metrics.json"));
  EXPECT_EQ(metrics["per_view"][0]["view"], "img_000.png");
  EXPECT_EQ(metrics["per_view"][1]["view"], "img_008.png");
  // Sources: the three non-test views (not 0, not 8) whose centres (row entries 3, 8, 13) are
  // nearest to img_008's, nearest first.
  auto centre = [&](int i) { return Eigen::Vector3d(rows[i][3], rows[i][8], rows[i][13]); };
  std::vector<std::pair<double, int>> by_distance;
  for (int i = 1; i < 10; ++i)
    if (i != 8) by_distance.emplace_back((centre(i) - centre(8)).norm(), i);
  std::sort(by_distance.begin(), by_distance.end());
  char expected[64];
  std::snprintf(expected, sizeof(expected), "img_%03d.png img_%03d.png img_%03d.png", by_distance[0].second, by_distance[1].second,
                by_distance[2].second);
  EXPECT_EQ(metrics["per_view"][1]["sources"], expected);
  EXPECT_EQ(metrics["resolution"][0], 32);
  EXPECT_TRUE(metrics["complete_protocol"].get<bool>());
  for (const char* f : {"views/img_000_render.png", "views/img_000_truth.png", "views/img_008_depth.png", "per_view.csv"})
    EXPECT_TRUE(std::filesystem::exists(dir / "eval" / f)) << f;

  // Sources encoded at half their size: coarser feature maps, another render, the same images scored.
  o.feature_scale = 0.5;
  o.out = (dir / "half").string();
  const EvalSummary half = Evaluate(o);
  const auto half_metrics = nlohmann::json::parse(ReadFile(dir / "half/metrics.json"));
  EXPECT_EQ(half_metrics["feature_scale"], 0.5);
  EXPECT_EQ(half_metrics["resolution"][0], 32);
  EXPECT_NE(half.psnr, s.psnr);
  o.feature_scale = 0;
  EXPECT_THROW(o.Check(), Error);
  o.feature_scale = 2;  // enlarged (bilinear): finer feature maps than the image's own
  EXPECT_NO_THROW(o.Check());
  o.feature_scale = 5;
  EXPECT_THROW(o.Check(), Error);
}

// Sources encoded above their size: the feature maps grow with the enlarged input (H/4 of it).
TEST(EvaluateTest, AFeatureScaleAboveOneGivesFinerFeatureMaps) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 10, 256, 192, 8);  // images_8: 32 x 24
  const ProtocolScene p = LoadProtocolScene((dir / "scene").string(), "llff");
  torch::manual_seed(0);
  Network network(testing::TinyStageConfig());
  network->eval();
  FeatureCache cache;
  const SourceViews one = cache.Sources(network, p.data, {1, 2}, 1);
  const SourceViews two = cache.Sources(network, p.data, {1, 2}, 2);
  ASSERT_EQ(one.features.dim(), 4);
  EXPECT_EQ(one.features.size(2), 6);   // 24 / 4
  EXPECT_EQ(one.features.size(3), 8);   // 32 / 4
  EXPECT_EQ(two.features.size(2), 12);  // 48 / 4
  EXPECT_EQ(two.features.size(3), 16);  // 64 / 4
}

// Averaging a render with the flipped render of the mirrored scene makes the result exactly
// mirror-equivariant, whatever the weights: the average for the mirrored scene must be the mirror
// image of the average for the scene, while the plain renders of a random network are not.
TEST(EvaluateTest, MirrorAveragedRendersOfAMirroredSceneAreMirrorImages) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 10, 256, 192, 8);
  const ProtocolScene p = LoadProtocolScene((dir / "scene").string(), "llff");
  TrainingScene mirrored = p.data;
  for (TrainingView& v : mirrored.views) v = MirroredView(v);
  torch::manual_seed(0);
  Network network(testing::TinyStageConfig());
  network->eval();
  const int target = p.test.back();
  const std::vector<int> sources = p.SourcesFor(target);
  ProtocolConfig config;
  config.render.coarse_samples = 6;
  config.render.fine_samples = 4;
  config.render.inverse_depth = true;
  // Max |a - flip(b)| over the image.
  auto flipped_gap = [](const cv::Mat& a, const cv::Mat& b) {
    cv::Mat f;
    cv::flip(b, f, 1);
    return cv::norm(a, f, cv::NORM_INF);
  };
  auto render = [&](const TrainingScene& scene, bool average) {
    FeatureCache cache;
    config.mirror_average = average;
    return RenderTarget(network, scene, target, sources, config, &cache);
  };
  const ViewResult plain = render(p.data, false), plain_mirrored = render(mirrored, false);
  const ViewResult average = render(p.data, true), average_mirrored = render(mirrored, true);
  const double plain_gap = flipped_gap(plain.rgb, plain_mirrored.rgb);
  EXPECT_GT(plain_gap, 3e-4);  // a random network is not symmetric
  EXPECT_LT(flipped_gap(average.rgb, average_mirrored.rgb), plain_gap / 100);
  EXPECT_LT(flipped_gap(average.depth, average_mirrored.depth), 1e-4 * p.data.views[target].far);
  // The average is the mean of the plain render and the flipped plain render of the mirror.
  cv::Mat flipped;
  cv::flip(plain_mirrored.rgb, flipped, 1);
  const cv::Mat expected = 0.5 * (plain.rgb + flipped);
  EXPECT_LT(cv::norm(average.rgb, expected, cv::NORM_INF), 1e-5);
  // The scores are of the averaged image against the unflipped truth.
  EXPECT_NEAR(average.psnr, Psnr(average.rgb, average.truth), 1e-9);
}

}  // namespace
}  // namespace sparsenvs
