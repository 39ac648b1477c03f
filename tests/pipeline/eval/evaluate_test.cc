// The evaluation protocol on a generated LLFF scene: which views, which sources, what is written.
#include "pipeline/eval/evaluate.h"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <sstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "io/llff.h"
#include "pipeline/common/metrics.h"
#include "pipeline/eval/bench.h"
#include "pipeline/eval/protocol.h"
#include "pipeline/render/checkpoint.h"
#include "model/sampling.h"
#include "pipeline/render/render_image.h"
#include "tests/model/network_fixtures.h"
#include "tests/pipeline/tiny_weights.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

// proc(5): the "cpu" line of /proc/stat holds user, nice, system, idle, iowait, irq, softirq,
// steal, guest and guest_nice, in ticks; guest time is already counted in user and nice.
TEST(BenchTest, CpuStealIsTheStealTicksShareOfAllTicks) {
  const CpuTimes a = ParseCpuLine("cpu  8219940 5341294 1537652 1470564 6033 0 3070 68881 0 0");
  EXPECT_DOUBLE_EQ(a.total, 8219940.0 + 5341294 + 1537652 + 1470564 + 6033 + 0 + 3070 + 68881);
  EXPECT_DOUBLE_EQ(a.steal, 68881);
  const CpuTimes b = ParseCpuLine("cpu  8221109 5341294 1537674 1470918 6033 0 3076 69354 5 0");
  // 10 s on 2 cores: 1169 user, 22 system, 354 idle, 6 softirq and 473 stolen ticks.
  EXPECT_NEAR(StealShare(a, b), 473.0 / (1169 + 22 + 354 + 6 + 473), 1e-12);
  EXPECT_EQ(ParseCpuLine("cpu0 1 2 3 4 5 6 7 8").total, 0);  // one core's line, not the sum
  EXPECT_EQ(ParseCpuLine("cpu 1 2 3").total, 0);
  EXPECT_EQ(StealShare(CpuTimes{}, b), -1);
  EXPECT_EQ(StealShare(b, b), -1);
  const CpuTimes now = ReadCpuTimes();  // Linux: readable, steal within the total
  EXPECT_GT(now.total, 0);
  EXPECT_LE(now.steal, now.total);
}

// eval-llff --protocol sparse3 on ten views: test views 0 and 8, and the train views 1-7 and 9 at
// positions 0, 4 and 7 of those 8 (round(linspace(0, 7, 3)) = 0, 4 (3.5 to even), 7) render both,
// written to metrics.json and to every row. Three views leave two candidates: refused, nothing written.
TEST(EvaluateTest, TheSparseProtocolRendersEveryViewFromTheSameSourcesOrRefusesBeforeWriting) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 10, 256, 192, 8);  // images_8: 32 x 24
  EvalOptions o;
  o.scene = (dir / "scene").string();
  o.protocol = "llff";
  o.sources = "sparse3";
  o.checkpoint = testing::SaveTinyCheckpoint((dir / "tiny.ckpt").string());
  o.out = (dir / "eval").string();
  o.Check();
  EXPECT_EQ(Evaluate(o).views, 2);
  const nlohmann::json m = nlohmann::json::parse(ReadFile(dir / "eval/metrics.json"));
  EXPECT_EQ(m["source_protocol"], "sparse3");
  ASSERT_EQ(m["fixed_sources"].size(), 3u);
  const std::string sources = m["fixed_sources"][0].get<std::string>() + " " + m["fixed_sources"][1].get<std::string>() + " " +
                              m["fixed_sources"][2].get<std::string>();
  for (const auto& row : m["per_view"]) EXPECT_EQ(row["sources"], sources);
  const Scene written = LoadLlffScene(dir / "scene", 8);
  EXPECT_EQ(sources, written.views[1].name + " " + written.views[5].name + " " + written.views[9].name);

  testing::WriteSyntheticLlffScene(dir / "small", 3, 256, 192, 8);
  o.scene = (dir / "small").string();
  o.out = (dir / "small_eval").string();
  testing::ExpectError([&] { Evaluate(o); }, "2 candidate source views, the protocol takes 3");
  EXPECT_FALSE(std::filesystem::exists(dir / "small_eval"));
  o.sources = "sparse4";
  EXPECT_THROW(o.Check(), Error);
}

TEST(BenchTest, EveryConfigurationGetsARowAgainstTheBaseline) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 10, 256, 192, 8);  // images_8: 32 x 24
  BenchOptions o;
  o.scene = (dir / "scene").string();
  o.checkpoint = testing::SaveTinyCheckpoint((dir / "tiny.ckpt").string());  // 6 coarse + 4 fine samples
  o.out = (dir / "bench").string();
  o.sweeps = {"coarse=3,12"};
  o.configs = {"render_scale=0.5;fine=0"};
  Bench(o);
  std::istringstream csv(ReadFile(dir / "bench/bench.csv"));
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line, "config,psnr,ssim,seconds_per_view,rays_per_second,samples_per_ray,peak_memory_mb,speedup,psnr_change,pareto,cpu_steal,matmul_gflops,seconds_per_view_at_100_gflops");
  std::vector<std::vector<std::string>> rows;
  while (std::getline(csv, line)) {
    std::vector<std::string> fields;
    std::istringstream in(line);
    for (std::string f; std::getline(in, f, ',');) fields.push_back(f);
    rows.push_back(fields);
  }
  ASSERT_EQ(rows.size(), 4u);
  EXPECT_EQ(rows[0][0], "\"baseline\"");
  EXPECT_EQ(rows[1][0], "\"coarse=3\"");
  EXPECT_EQ(rows[3][0], "\"render_scale=0.5;fine=0\"");
  EXPECT_DOUBLE_EQ(std::stod(rows[0][7]), 1);  // the baseline's speed-up and PSNR change
  EXPECT_DOUBLE_EQ(std::stod(rows[0][8]), 0);
  // Samples per ray follow the sample counts (coarse + fine, less the few no source sees).
  EXPECT_LE(std::stod(rows[0][5]), 10);
  EXPECT_GT(std::stod(rows[0][5]), 7);
  EXPECT_LE(std::stod(rows[1][5]), 7);
  EXPECT_GT(std::stod(rows[2][5]), std::stod(rows[0][5]));
  EXPECT_LE(std::stod(rows[3][5]), 6);
  for (const auto& row : rows) {
    ASSERT_EQ(row.size(), 13u);
    EXPECT_NEAR(std::stod(row[8]), std::stod(row[1]) - std::stod(rows[0][1]), 1e-4);
    EXPECT_NEAR(std::stod(row[7]), std::stod(rows[0][3]) / std::stod(row[3]), 1e-3 * std::stod(row[7]));
    const double steal = std::stod(row[10]);
    EXPECT_GE(steal, 0);
    EXPECT_LE(steal, 1);
    // The calibration: a positive product rate, and the seconds scaled by it to 100 GFLOP/s.
    const double gflops = std::stod(row[11]);
    EXPECT_GT(gflops, 0);
    EXPECT_NEAR(std::stod(row[12]), std::stod(row[3]) * gflops / 100, 1e-3 * std::stod(row[12]));
  }
  EXPECT_TRUE(std::filesystem::exists(dir / "bench/bench.png"));
  EXPECT_NE(ReadFile(dir / "bench/profile.csv").find("view_fusion"), std::string::npos);
}

TEST(BenchTest, KeysAndValuesAreCheckedBeforeAnythingLoads) {
  BenchOptions o;
  o.scene = "no-such-scene";  // Check reads no files: only the settings are parsed
  o.sweeps = {"coarse=2,64"};
  o.configs = {"surface=24;surface_context=16;bf16=1"};
  EXPECT_NO_THROW(o.Check());
  auto refused = [&](std::vector<std::string> sweeps, std::vector<std::string> configs, const std::string& must_mention) {
    o.sweeps = std::move(sweeps), o.configs = std::move(configs);
    testing::ExpectError([&] { o.Check(); }, must_mention);
  };
  refused({"coarsee=3"}, {}, "unknown key 'coarsee'");
  refused({"coarse=1"}, {}, "coarse=1 is not a valid setting");  // one coarse sample cannot be composited
  refused({"render_scale=1.5"}, {}, "render_scale=1.5");
  refused({}, {"surface=24;bf16=2"}, "bf16=2");
  refused({}, {"surface=x"}, "'x' is not a number");
  refused({}, {"surface"}, "is not key=value");
  // The help lists every key the parser takes, each with its range.
  const std::string help = BenchKeysHelp();
  for (const char* key : {"coarse", "fine", "views", "surface", "surface_context", "surface_empty", "bf16", "mirror"})
    EXPECT_NE(help.find(std::string("\n  ") + key + " "), std::string::npos) << key;
}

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
  o.feature_scale = 2;

  // A reconstruction beside the scene (as `prepare` leaves sparse/0): its frame a third of the
  // scene's, 12 points in front of each test view observed there. The depth is scored at each.
  const Scene scene = LoadLlffScene(dir / "scene", 8);
  ColmapModel model;
  model.cameras[1] = ColmapFromCamera(scene.views[0].camera, 1);
  uint64_t next = 1;
  for (uint32_t i = 0; i < scene.views.size(); ++i) {
    const SceneView& v = scene.views[i];
    ColmapImage image;
    image.image_id = i + 1, image.camera_id = 1, image.name = v.name;
    Rigid3 pose = v.cam_from_world;
    pose.centre /= 3;
    image.qvec = ColmapQvec(pose), image.tvec = pose.translation();
    if (v.split == "test")
      for (int k = 0; k < 12; ++k, ++next) {
        const Eigen::Vector2d pixel(2.5 + 2.5 * k, 3.5 + 1.5 * k);
        ColmapPoint3D point;
        point.point3d_id = next;
        point.xyz = pose.rotation.transpose() * (v.camera.Unproject(pixel) * 0.5) + pose.centre;
        point.track.push_back({image.image_id, static_cast<uint32_t>(k)});
        image.points2d.push_back(pixel), image.point3d_ids.push_back(next);
        model.points3d[next] = point;
      }
    model.images[i + 1] = image;
  }
  std::filesystem::create_directories(dir / "scene/sparse/0");
  WriteColmapModelBinary(model, dir / "scene/sparse/0");
  o.out = (dir / "depth").string();
  const EvalSummary depth = Evaluate(o);
  EXPECT_EQ(depth.depth_points, 24);
  const auto depth_metrics = nlohmann::json::parse(ReadFile(dir / "depth/metrics.json"));
  EXPECT_EQ(depth_metrics["depth"]["points"], 24);
  EXPECT_EQ(depth_metrics["depth"]["reference_views"], 10);
  EXPECT_NEAR(depth_metrics["depth"]["scale"].get<double>(), 3, 1e-9);
  EXPECT_EQ(depth_metrics["per_view"][1]["depth"]["points"], 12);
  EXPECT_NE(ReadFile(dir / "depth/per_view.csv").find(",depth_points,depth_median_abs_rel,"), std::string::npos);
  // off, a folder that is not there, and a reconstruction of other photos (auto: a notice, no score).
  o.depth_points = "off";
  o.out = (dir / "off").string();
  EXPECT_EQ(Evaluate(o).depth_points, 0);
  EXPECT_FALSE(nlohmann::json::parse(ReadFile(dir / "off/metrics.json")).contains("depth"));
  o.depth_points = (dir / "nowhere").string();
  o.out = (dir / "nowhere_eval").string();
  EXPECT_THROW(Evaluate(o), Error);
  EXPECT_FALSE(std::filesystem::exists(dir / "nowhere_eval/metrics.json"));
  for (auto& [id, image] : model.images) image.name = "other_" + image.name;
  WriteColmapModelBinary(model, dir / "scene/sparse/0");
  o.depth_points = "auto";
  o.out = (dir / "other").string();
  EXPECT_EQ(Evaluate(o).depth_points, 0);
}

// Five cameras around a target at the origin looking down +z: two near it but turned away (20°,
// 30°), two far from it looking almost its way (0°, 1°). The LLFF protocol ranks by centre
// distance and the Blender one by angle, whatever kind the scene was classified as; other callers
// rank by the kind.
TEST(EvaluateTest, ProtocolSourcesFollowTheProtocolWhateverTheScenesKind) {
  auto camera = [](const Eigen::Vector3d& centre, double yaw_deg) {
    TrainingView v;
    v.cam_from_world.rotation = Eigen::AngleAxisd(yaw_deg * M_PI / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
    v.cam_from_world.centre = centre;
    return v;
  };
  ProtocolScene p;
  p.data.kind = SceneKind::kObject;
  p.data.views = {camera({0, 0, 0}, 0), camera({0.1, 0, 0}, 20), camera({0, 0, 5}, 0), camera({0.2, 0, 0}, 30), camera({5, 0, 0}, 1)};
  p.test = {0};
  p.train = {1, 2, 3, 4};
  p.llff = true;
  EXPECT_EQ(p.SourcesFor(0, 2), (std::vector<int>{1, 3}));
  p.llff = false;
  EXPECT_EQ(p.SourcesFor(0, 2), (std::vector<int>{2, 4}));
  EXPECT_EQ(NearestViews(p.data, 0, p.train, 2), (std::vector<int>{2, 4}));
  p.data.kind = SceneKind::kForwardFacing;
  EXPECT_EQ(NearestViews(p.data, 0, p.train, 2), (std::vector<int>{1, 3}));
  EXPECT_EQ(p.SourcesFor(0, 2), (std::vector<int>{2, 4}));  // still Blender
}

// numpy.linspace(0, n - 1, k) rounded by Python's round (halves to even), as RegNeRF picks its sources:
// linspace(0, 17, 3) = [0, 8.5, 17] gives 8, not 9; linspace(0, 19, 3) = [0, 9.5, 19] gives 10.
TEST(EvaluateTest, SpreadIndicesAreRegNerfsRoundedLinspace) {
  EXPECT_EQ(SpreadIndices(17, 3), (std::vector<int>{0, 8, 16}));
  EXPECT_EQ(SpreadIndices(18, 3), (std::vector<int>{0, 8, 17}));
  EXPECT_EQ(SpreadIndices(20, 3), (std::vector<int>{0, 10, 19}));
  EXPECT_EQ(SpreadIndices(17, 2), (std::vector<int>{0, 16}));
  EXPECT_EQ(SpreadIndices(7, 4), (std::vector<int>{0, 2, 4, 6}));
  EXPECT_EQ(SpreadIndices(2, 2), (std::vector<int>{0, 1}));
}

// The sparse-input protocol's sources: the same for every test view; LLFF by the rounded linspace over
// the train views in file order, Blender by DietNeRF's frame list over transforms_train.json's frames
// (validation frames are no candidates); too few candidates or no test view is refused.
TEST(EvaluateTest, FixedSourcesFollowTheSparseInputProtocol) {
  ProtocolScene llff;
  llff.data.name = "line";
  for (int i = 0; i < 20; ++i) {
    TrainingView v;
    v.split = i % 8 == 0 ? "test" : "train";
    v.cam_from_world.centre = Eigen::Vector3d(i, 0, 0);
    llff.data.views.push_back(v);
    (i % 8 == 0 ? llff.test : llff.train).push_back(i);
  }
  // Train views 1..7, 9..15, 17..19: positions 0, 8 and 16 of those 17.
  EXPECT_EQ(llff.FixedSources(3), (std::vector<int>{1, 10, 19}));
  EXPECT_EQ(llff.FixedSources(2), (std::vector<int>{1, 19}));
  ViewConfig config;
  config.fixed_sources = true;
  EXPECT_EQ(llff.Sources(0, config), llff.Sources(16, config));
  config.fixed_sources = false;
  EXPECT_NE(llff.Sources(0, config), llff.Sources(16, config));
  EXPECT_THROW(llff.FixedSources(1), Error);
  EXPECT_THROW(llff.FixedSources(18), Error);

  ProtocolScene blender;
  blender.llff = false;
  for (int i = 0; i < 105; ++i) {
    TrainingView v;
    v.split = i < 5 ? "val" : "train";  // five validation frames first: the train frames' own order counts
    blender.data.views.push_back(v);
    blender.train.push_back(i);
  }
  blender.data.views.push_back(TrainingView{});
  blender.test = {105};
  EXPECT_EQ(blender.FixedSources(3), (std::vector<int>{5 + 26, 5 + 86, 5 + 2}));
  EXPECT_EQ(blender.FixedSources(2), (std::vector<int>{5 + 26, 5 + 86}));
  // A scene with fewer train frames than the list needs takes the rounded linspace.
  blender.train.resize(50);
  EXPECT_EQ(blender.FixedSources(3), (std::vector<int>{5, 5 + 22, 49}));
  blender.test.clear();
  EXPECT_THROW(blender.FixedSources(3), Error);

  EXPECT_EQ(ParseSourceProtocol("sparse2").count(), 2);
  EXPECT_TRUE(ParseSourceProtocol("sparse3").fixed());
  EXPECT_FALSE(ParseSourceProtocol("nearest3").fixed());
  EXPECT_THROW(ParseSourceProtocol("sparse4"), Error);
  EXPECT_THROW(ParseSourceProtocol("nearest"), Error);
}

// An LLFF folder with images_8/ is scored on it as it is; one with only images/ (as `prepare`
// writes) on its images brought to the working size, the longest side kProtocolMaxSize.
TEST(EvaluateTest, LlffFoldersWithoutImages8AreScoredAtTheWorkingSize) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "release", 9, 1024, 768, 8);  // images_8: 128 x 96
  ProtocolScene p = LoadProtocolScene((dir / "release").string(), "llff");
  EXPECT_EQ(p.data.width(), 128);
  EXPECT_EQ(p.data.height(), 96);
  testing::WriteSyntheticLlffScene(dir / "prepared", 9, 1008, 756, 1);  // images/: 1008 x 756
  p = LoadProtocolScene((dir / "prepared").string(), "llff");
  EXPECT_EQ(p.data.width(), kProtocolMaxSize);
  EXPECT_EQ(p.data.height(), 378);
  EXPECT_EQ(p.test, (std::vector<int>{0, 8}));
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
  ViewConfig config;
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

TEST(EvaluateTest, ATargetIsCompositedOnlyWhereTheWeightsAndTheSceneBothHaveABackground) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 10, 128, 96, 8);
  const ProtocolScene p = LoadProtocolScene((dir / "scene").string(), "llff");
  torch::manual_seed(0);
  Network network(testing::TinyStageConfig());
  network->eval();
  const int target = p.test.back();
  ViewConfig config;
  config.render.coarse_samples = 6;
  config.render.fine_samples = 4;
  auto render = [&](const TrainingScene& scene, bool composite) {
    network->config.composite_background = composite;
    FeatureCache cache;
    return RenderTarget(network, scene, target, p.SourcesFor(target), config, &cache).rgb;
  };
  TrainingScene grey = p.data;
  grey.background = std::array<float, 3>{0.5f, 0.5f, 0.5f};
  const cv::Mat plain = render(p.data, false);
  // Weights trained on black: only a ray that no source sees, black without a background, takes it.
  const cv::Mat unseen = render(grey, false);
  int taken = 0;
  for (int y = 0; y < plain.rows; ++y)
    for (int x = 0; x < plain.cols; ++x) {
      const cv::Vec3f a = plain.at<cv::Vec3f>(y, x), b = unseen.at<cv::Vec3f>(y, x);
      if (a == b) continue;
      EXPECT_EQ(a, cv::Vec3f(0, 0, 0)) << x << "," << y;
      EXPECT_EQ(b, cv::Vec3f(0.5f, 0.5f, 0.5f)) << x << "," << y;
      ++taken;
    }
  EXPECT_LT(taken, plain.rows * plain.cols / 4);
  EXPECT_EQ(cv::norm(plain, render(p.data, true), cv::NORM_INF), 0);     // a scene without a background
  const cv::Mat composited = render(grey, true);
  double lowest, highest;
  const cv::Mat added = composited - plain;
  cv::minMaxLoc(added.reshape(1), &lowest, &highest);
  EXPECT_GE(lowest, -1e-6);   // the background only adds ...
  EXPECT_GT(highest, 1e-3);   // ... where a ray is left partly transparent
  EXPECT_LE(highest, 0.5 + 1e-6);
}

// RenderImage renders its tiles on every LibTorch thread at once. The reference is the same image
// rendered as one batch of rays on one thread: a tile written to the wrong rows, or two threads
// sharing state, would differ from it.
TEST(RenderImageTest, TilesOnTwoThreadsGiveTheImageOfOneBatchOnOneThread) {
  fixtures::Fixture f = fixtures::Build(3);
  f.network->eval();
  const int width = 20, height = 16;
  CameraTensors camera;
  camera.intrinsics = torch::tensor({{1.2 * width, 0.0, width / 2.0}, {0.0, 1.2 * width, height / 2.0}, {0.0, 0.0, 1.0}});
  fixtures::LookAt(torch::tensor({0.3, 0.2, -4.0}), torch::zeros({3}), &camera.rotation, &camera.translation);
  RenderOptions options;
  options.coarse_samples = 8, options.fine_samples = 8, options.inverse_depth = false;
  const double near = 2.5, far = 6.0;

  RenderOutput whole;
  {
    const fixtures::ThreadCount one(1);
    torch::NoGradGuard no_grad;
    whole = RenderRays(f.network, f.sources, PixelRays(camera, AllPixels(width, height), near, far), options);
  }
  std::vector<double> progress;
  RenderedImage tiled;
  {
    const fixtures::ThreadCount two(2);
    tiled = RenderImage(f.network, f.sources, camera, width, height, near, far, options, 16, [&](double p) { progress.push_back(p); });
  }

  const cv::Mat rgb = TensorToImage(whole.best().rgb.clamp(0, 1).view({height, width, 3}));
  torch::Tensor depth = whole.best().depth.contiguous();
  const cv::Mat depth_image(height, width, CV_32F, depth.data_ptr<float>());
  EXPECT_LT(cv::norm(tiled.rgb, rgb, cv::NORM_INF), 1e-5);
  EXPECT_LT(cv::norm(tiled.depth, depth_image, cv::NORM_INF), 1e-4);
  EXPECT_GT(whole.best().rgb.std().item<double>(), 1e-3) << "a constant image would not show misplaced tiles";
  EXPECT_NEAR(tiled.samples_per_ray, whole.samples_per_ray, 1e-9);
  // 320 rays in tiles of 16: one report per tile, rising to 1.
  ASSERT_EQ(progress.size(), 20u);
  EXPECT_TRUE(std::is_sorted(progress.begin(), progress.end()));
  EXPECT_DOUBLE_EQ(progress.back(), 1.0);
}

}  // namespace
}  // namespace sparsenvs

namespace sparsenvs {
namespace {

// Sampling where the surface is, against renders it must reproduce exactly: an interval of the whole
// [near, far] with K samples is the coarse-only render with K samples (spaced in depth); the interval of a ray's
// weight is where its cumulative weight crosses the given shares, recomputed here in fp64; and a
// guided image whose intervals all widen to [near, far] is the plain coarse-only image.
TEST(SurfaceSamplingTest, IntervalsAndGuidedRendersReproduceThePlainRenders) {
  fixtures::Fixture f = fixtures::Build(3);
  f.network->eval();
  torch::NoGradGuard no_grad;
  const int width = 12, height = 10;
  CameraTensors camera;
  camera.intrinsics = torch::tensor({{1.2 * width, 0.0, width / 2.0}, {0.0, 1.2 * width, height / 2.0}, {0.0, 0.0, 1.0}});
  fixtures::LookAt(torch::tensor({0.3, 0.2, -4.0}), torch::zeros({3}), &camera.rotation, &camera.translation);
  const double near = 2.5, far = 6.0;
  for (const bool inverse : {false, true}) {
    SCOPED_TRACE(inverse ? "inverse depth" : "depth");
    RenderOptions coarse_only;
    coarse_only.coarse_samples = 10, coarse_only.fine_samples = 0, coarse_only.inverse_depth = inverse;
    coarse_only.interval_mass = 0.2;
    RayBatch rays = PixelRays(camera, AllPixels(width, height), near, far);
    const RenderOutput plain = RenderRays(f.network, f.sources, rays, coarse_only);

    // The interval: the depth of the first sample where the cumulative weight reaches 0.1, and 0.9.
    const torch::Tensor z = StratifiedDepths(rays.near, rays.far, 10, inverse, c10::nullopt, {}).to(torch::kDouble);
    const torch::Tensor w = plain.coarse.weights.to(torch::kDouble);
    for (int64_t r = 0; r < w.size(0); ++r) {
      double total = 0, cumulative = 0;
      for (int64_t n = 0; n < 10; ++n) total += w[r][n].item<double>();
      double lo = -1, hi = -1;
      for (int64_t n = 0; n < 10; ++n) {
        cumulative += w[r][n].item<double>();
        if (lo < 0 && cumulative / total >= 0.1) lo = z[r][n].item<double>();
        if (hi < 0 && cumulative / total >= 0.9) hi = z[r][n].item<double>();
      }
      if (hi < 0) hi = z[r][9].item<double>();
      EXPECT_NEAR(plain.interval_near[r].item<double>(), lo, 1e-5) << r;
      EXPECT_NEAR(plain.interval_far[r].item<double>(), hi, 1e-5) << r;
    }

    if (inverse) continue;  // surface samples are spaced evenly in depth: the same as coarse ones only without inverse depth
    RenderOptions surface = coarse_only;
    surface.surface_samples = 10;
    surface.interval_mass = 0;
    rays.surface_near = rays.near, rays.surface_far = rays.far;
    const RenderOutput inside = RenderRays(f.network, f.sources, rays, surface);
    EXPECT_LT((inside.best().rgb - plain.best().rgb).abs().max().item<double>(), 1e-6);
    EXPECT_LT((inside.best().depth - plain.best().depth).abs().max().item<double>(), 1e-5);
    EXPECT_DOUBLE_EQ(inside.samples_per_ray, plain.samples_per_ray);

    // Guided: a margin wide enough to reach near and far, every low-resolution ray counted as holding a surface.
    SurfaceGuide guide;
    guide.scale = 0.5, guide.margin = 1e6, guide.empty_opacity = 0;
    const RenderedImage guided = RenderImage(f.network, f.sources, camera, width, height, near, far, surface, 16, {}, guide);
    RenderOptions no_intervals = coarse_only;
    no_intervals.interval_mass = 0;
    const RenderedImage reference = RenderImage(f.network, f.sources, camera, width, height, near, far, no_intervals, 16);
    EXPECT_LT(cv::norm(guided.rgb, reference.rgb, cv::NORM_INF), 1e-6);
    EXPECT_LT(cv::norm(guided.depth, reference.depth, cv::NORM_INF), 1e-5);
    EXPECT_DOUBLE_EQ(guided.guided_share, 1.0);
    EXPECT_GT(reference.rgb.at<cv::Vec3f>(5, 6)[0], 0) << "not an empty image";

    // Smooth neighbourhoods keep the grid's interpolation: a colour range above any there leaves
    // every pixel interpolated (the image of a guide that finds no surface, exactly); between, each
    // pixel is either its interpolation or its own render, and a wider range renders fewer.
    SurfaceGuide nothing_found = guide;
    nothing_found.empty_opacity = 2;
    const RenderedImage grid = RenderImage(f.network, f.sources, camera, width, height, near, far, surface, 16, {}, nothing_found);
    SurfaceGuide smooth = guide;
    smooth.smooth_colour = 2, smooth.smooth_depth = 1e9;
    const RenderedImage all_smooth = RenderImage(f.network, f.sources, camera, width, height, near, far, surface, 16, {}, smooth);
    EXPECT_DOUBLE_EQ(all_smooth.guided_share, 0.0);
    EXPECT_EQ(cv::norm(all_smooth.rgb, grid.rgb, cv::NORM_INF), 0);
    double previous_share = 1;
    bool some_mixed = false;
    for (const double range : {0.002, 0.01, 0.03, 0.1, 0.3}) {
      smooth.smooth_colour = range;
      const RenderedImage r = RenderImage(f.network, f.sources, camera, width, height, near, far, surface, 16, {}, smooth);
      EXPECT_LE(r.guided_share, previous_share) << range;
      previous_share = r.guided_share;
      some_mixed = some_mixed || (r.guided_share > 0 && r.guided_share < 1);
      int own = 0;
      for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x) {
          const cv::Vec3f p = r.rgb.at<cv::Vec3f>(y, x), g = grid.rgb.at<cv::Vec3f>(y, x), full = guided.rgb.at<cv::Vec3f>(y, x);
          const bool interpolated_here = cv::norm(p - g, cv::NORM_INF) == 0, rendered_here = cv::norm(p - full, cv::NORM_INF) < 1e-6;
          EXPECT_TRUE(interpolated_here || rendered_here) << range << " at " << x << "," << y;
          own += rendered_here && !interpolated_here;
        }
      EXPECT_LE(own, std::lround(r.guided_share * width * height)) << range;
    }
    EXPECT_TRUE(some_mixed) << "no colour range split the pixels";

    // No low-resolution ray holds a surface: each pixel takes the grid's interpolated result, or
    // with render_empty its own render from the context samples alone, the coarse-only render.
    SurfaceGuide none = guide;
    none.empty_opacity = 2;
    RenderOptions context = surface;
    context.surface_context = 10;
    const RenderedImage interpolated = RenderImage(f.network, f.sources, camera, width, height, near, far, context, 16, {}, none);
    EXPECT_DOUBLE_EQ(interpolated.guided_share, 0.0);
    EXPECT_GT(cv::norm(interpolated.rgb, reference.rgb, cv::NORM_INF), 1e-3) << "the grid's interpolation is not the full render";
    none.render_empty = true;
    const RenderedImage rendered = RenderImage(f.network, f.sources, camera, width, height, near, far, context, 16, {}, none);
    EXPECT_LT(cv::norm(rendered.rgb, reference.rgb, cv::NORM_INF), 1e-6);
    EXPECT_LT(cv::norm(rendered.depth, reference.depth, cv::NORM_INF), 1e-5);
  }
  testing::ExpectError([] { CheckSurfaceSampling(-1, 0, 0.25); }, "--surface-samples");
  CheckSurfaceSampling(0, 16, 0.25);  // --surface-samples 0 alone turns surface sampling off (the default context is unused)
  testing::ExpectError([] { CheckSurfaceSampling(16, 0, 1); }, "--surface-scale");
  CheckSurfaceSampling(24, 8, 0.25);
  testing::ExpectError([] { CheckSampleCounts(1, -1); }, "--coarse-samples must be 0 (the weights') or at least 2, got 1");
  testing::ExpectError([] { CheckSampleCounts(-3, -1); }, "--coarse-samples");
  testing::ExpectError([] { CheckSampleCounts(0, -2); }, "--fine-samples must be -1");
  CheckSampleCounts(0, -1);
  CheckSampleCounts(16, 0);
}

TEST(BenchTest, TheParetoFrontLeavesOutWhatIsSlowerForNoBetterAScore) {
  // (seconds per view, PSNR): the third only repeats the second's score, 1e-7 dB higher, slower.
  const std::vector<std::pair<double, double>> points = {{38.9, 23.3585}, {6.5, 23.4302}, {22.4, 23.4302001}, {5.5, 23.2351}, {10.0, 23.3585}};
  EXPECT_TRUE(ParetoDominated(points, 0));   // slower and worse than the second
  EXPECT_FALSE(ParetoDominated(points, 1));
  EXPECT_TRUE(ParetoDominated(points, 2));   // the same score as the second, 3.4 times the time
  EXPECT_FALSE(ParetoDominated(points, 3));  // the fastest
  EXPECT_TRUE(ParetoDominated(points, 4));
  // Two configurations alike in both: neither leaves the front.
  EXPECT_FALSE(ParetoDominated({{5, 20}, {5, 20}}, 0));
  // A real gain at the same time does count.
  EXPECT_TRUE(ParetoDominated({{5, 20}, {5, 20.01}}, 0));
}

}  // namespace
}  // namespace sparsenvs
