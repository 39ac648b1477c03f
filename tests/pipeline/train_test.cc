// The trainer and its checkpoints: a resumed run is the same run, checkpoints round-trip, and
// bad checkpoints or evaluation scenes are refused.
#include "pipeline/train.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <optional>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <set>

#include "io/atomic_file.h"
#include "io/check.h"
#include "pipeline/checkpoint.h"
#include "pipeline/plot.h"
#include "pipeline/protocol.h"
#include "pipeline/synth.h"
#include "pipeline/training_data.h"
#include "tests/model/network_fixtures.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

TrainOptions TinyRun(const fs::path& data, const fs::path& out, int steps) {
  TrainOptions o;
  o.data = data.string();
  o.validation_scenes = {"scene_v"};
  o.out = out.string();
  o.steps = steps;
  o.batch_rays = 32;
  o.log_every = 5;
  o.checkpoint_every = 5;
  o.validate_every = 10;
  o.max_image_size = 64;
  NetworkConfig& c = o.network;
  c.enc_channels_1 = 8, c.enc_channels_2 = 8, c.enc_channels_3 = 8, c.enc_channels_4 = 16;
  c.feature_transformer_layers = 1, c.feature_transformer_heads = 2, c.feature_dim = 8;
  c.fusion_dim = 8, c.fusion_layers = 1, c.fusion_heads = 2, c.ray_heads = 2;
  c.density_hidden = 8, c.color_hidden = 8, c.coarse_samples = 6, c.fine_samples = 4;
  return o;
}

TEST(TrainTest, TenStepsThenTenResumedEqualTwentyStraight) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "data/scene_a", 6, 64, 48, 1, 1);
  testing::WriteSyntheticLlffScene(dir / "data/scene_b", 5, 64, 48, 1, 2);
  testing::WriteSyntheticLlffScene(dir / "data/scene_v", 4, 64, 48, 1, 3);  // validation only
  Train(TinyRun(dir / "data", dir / "straight", 20));
  Train(TinyRun(dir / "data", dir / "resumed", 10));
  TrainOptions more = TinyRun(dir / "data", dir / "resumed", 20);
  more.resume = true;
  const TrainSummary summary = Train(more);
  EXPECT_EQ(summary.first_step, 10);
  EXPECT_EQ(summary.last_step, 20);

  const Checkpoint a = LoadCheckpoint(dir / "straight/latest.ckpt");
  const Checkpoint b = LoadCheckpoint(dir / "resumed/latest.ckpt");
  EXPECT_EQ(a.meta["step"], 20);
  // Validation ran on the held-back scene at steps 10 and 20, identically in both runs.
  ASSERT_EQ(a.meta["validation"].size(), 2u);
  EXPECT_EQ(a.meta["validation"][1][1], "scene_v");
  EXPECT_EQ(a.meta["validation"], b.meta["validation"]);
  ASSERT_EQ(a.tensors.size(), b.tensors.size());
  int adam_tensors = 0;
  for (const auto& [name, tensor] : a.tensors) {
    ASSERT_TRUE(b.tensors.count(name)) << name;
    EXPECT_TRUE(torch::equal(tensor, b.tensors.at(name))) << name << " differs after resuming";
    adam_tensors += name.rfind("adam/", 0) == 0;
  }
  EXPECT_GT(adam_tensors, 0);
  // The weights moved: the run trained.
  torch::manual_seed(0);
  Network fresh(TinyRun(dir / "data", dir / "x", 1).network);
  EXPECT_FALSE(torch::equal(fresh->named_parameters()["density_mlp.6.weight"], a.tensors.at("model/density_mlp.6.weight")));
  // The log has one row per 5 steps, with no duplicates from the resumed part.
  const std::string log = ReadFile(dir / "resumed/train_log.csv");
  EXPECT_EQ(std::count(log.begin(), log.end(), '\n'), 5) << log;
  EXPECT_TRUE(fs::exists(dir / "resumed/training_curve.png"));
}

TEST(TrainTest, AResumedRunWithNoStepsLeftLeavesItsFilesAsTheyWere) {
  // DEFAULT_COMMAND.sh reruns each finished leg to its step: the committed files must not change.
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "data/scene_a", 6, 64, 48, 1, 1);
  testing::WriteSyntheticLlffScene(dir / "data/scene_v", 4, 64, 48, 1, 3);
  Train(TinyRun(dir / "data", dir / "run", 10));
  const std::vector<std::string> files = {"latest.ckpt", "train_log.csv", "training_curve.png"};
  std::vector<std::string> before;
  for (const std::string& f : files) before.push_back(ReadFile(dir / "run" / f));
  TrainOptions again = TinyRun(dir / "data", dir / "run", 10);
  again.resume = true;
  const TrainSummary summary = Train(again);
  EXPECT_EQ(summary.first_step, 10);
  EXPECT_EQ(summary.last_step, 10);
  for (size_t i = 0; i < files.size(); ++i) EXPECT_EQ(ReadFile(dir / "run" / files[i]), before[i]) << files[i] << " was rewritten";
  // One step more is written as before.
  again.steps = 11;
  Train(again);
  EXPECT_EQ(LoadCheckpoint(dir / "run/latest.ckpt").meta["step"], 11);
}

TEST(TrainTest, KeptSnapshotsHoldTheWeightsOfTheirStepWithoutAdam) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "data/scene_a", 5, 64, 48, 1, 1);
  testing::WriteSyntheticLlffScene(dir / "data/scene_v", 4, 64, 48, 1, 3);
  TrainOptions o = TinyRun(dir / "data", dir / "kept", 10);
  o.keep_every = 5;
  Train(o);
  Train(TinyRun(dir / "data", dir / "five", 5));  // the same run stopped at step 5
  EXPECT_EQ(SnapshotName(5), "step_000005.ckpt");
  std::set<std::string> files;
  for (const auto& entry : fs::directory_iterator(dir / "kept")) files.insert(entry.path().filename().string());
  EXPECT_EQ(files, (std::set<std::string>{"latest.ckpt", "step_000005.ckpt", "step_000010.ckpt", "train_log.csv", "training_curve.png"}));

  const Checkpoint latest = LoadCheckpoint(dir / "kept/latest.ckpt"), five = LoadCheckpoint(dir / "five/latest.ckpt");
  for (const auto& [step, reference] : std::map<int, const Checkpoint*>{{5, &five}, {10, &latest}}) {
    const Checkpoint kept = LoadCheckpoint(dir / "kept" / SnapshotName(step));
    EXPECT_EQ(kept.meta["step"], step);
    EXPECT_FALSE(HasAdamState(kept));
    EXPECT_FALSE(kept.tensors.count("rng/generator"));
    int weights = 0;
    for (const auto& [name, tensor] : reference->tensors) {
      if (name.rfind("model/", 0) != 0) continue;
      ASSERT_TRUE(kept.tensors.count(name)) << name;
      EXPECT_TRUE(torch::equal(tensor, kept.tensors.at(name))) << name << " at step " << step;
      ++weights;
    }
    EXPECT_EQ(weights, static_cast<int>(kept.tensors.size()));
  }
  // The two snapshots differ: each holds its own step.
  const Checkpoint kept5 = LoadCheckpoint(dir / "kept/step_000005.ckpt");
  EXPECT_FALSE(torch::equal(kept5.tensors.at("model/density_mlp.6.weight"), latest.tensors.at("model/density_mlp.6.weight")));
  o.keep_every = -1;
  testing::ExpectError([&] { o.Check(); }, "--keep-every");
}

TEST(PlotTest, TicksAreRoundStepsInsideTheRange) {
  // Worked by hand: 10..16000 over about 6 ticks is 2665 a tick, nearest to 2000 of 1000 / 2000 /
  // 5000 on a log scale; 13.47..32.18 is 3.12, nearer 2 than 5; -0.05..1.05 is 0.18, nearest 0.2.
  auto near = [](const std::vector<double>& got, const std::vector<double>& want) {
    ASSERT_EQ(got.size(), want.size());
    for (size_t i = 0; i < got.size(); ++i) EXPECT_NEAR(got[i], want[i], 1e-9 * std::max(1.0, std::abs(want[i])));
  };
  near(NiceTicks(10, 16000), {2000, 4000, 6000, 8000, 10000, 12000, 14000, 16000});
  near(NiceTicks(13.47, 32.18), {14, 16, 18, 20, 22, 24, 26, 28, 30, 32});
  near(NiceTicks(-0.05, 1.05), {0, 0.2, 0.4, 0.6, 0.8, 1.0});
  EXPECT_FALSE(std::signbit(NiceTicks(-0.05, 1.05)[0]));  // a tick at zero prints as 0, not -0
  EXPECT_TRUE(NiceTicks(1, 1).empty());
  EXPECT_TRUE(NiceTicks(0, INFINITY).empty());
}

TEST(PlotTest, NoPointIsDrawnOnTheFrameOrUnderTheLegend) {
  // Points at the data's extremes, two of them under the legend's usual top-right place, none at
  // the top left; the axes have 5 % margins, the plot area spans x 70..780 and y 40..450 of the
  // 800 x 500 canvas.
  testing::TempDir dir;
  PlotSeries points{"a label long enough to make a wide legend box", {0, 10, 10, 9}, {0, 0.5, 1, 0.97}, true};
  PlotToPng(dir / "p.png", "t", "x", "y", {points});
  const cv::Mat png = cv::imread((dir / "p.png").string());
  ASSERT_EQ(png.cols, 800);
  ASSERT_EQ(png.rows, 500);
  for (size_t i = 0; i < points.x.size(); ++i) {
    const double fx = (points.x[i] + 0.5) / 11.0, fy = (points.y[i] + 0.05) / 1.1;
    const int col = 70 + static_cast<int>(fx * 710), row = 450 - static_cast<int>(fy * 410);
    const cv::Vec3b colour = png.at<cv::Vec3b>(row, col);
    EXPECT_EQ(colour, cv::Vec3b(180, 119, 31)) << "point " << i << " at (" << col << ", " << row << ") is hidden or off the data";
    EXPECT_GT(col, 74) << "point " << i << " on the frame";
    EXPECT_LT(col, 776) << "point " << i << " on the frame";
  }
}

TEST(PlotTest, WhereEveryCornerHidesAMarkerTheLegendGetsABandAboveTheData) {
  // A training curve's case: a line zig-zagging between 0 and 1 over the whole x range, and markers
  // (validation) in all four corners of the data, each under the legend's box in that corner
  // without headroom. Every marker's colour (the second series') must show in its column, in its
  // half of the plot: the columns follow from x alone (the x axis does not move), the rows do not.
  testing::TempDir dir;
  PlotSeries line{"a batch line with a label long enough to make a wide legend box", {}, {}};
  for (int i = 0; i <= 100; ++i) line.x.push_back(i), line.y.push_back(i % 2);
  const PlotSeries markers{"markers", {0, 100, 0, 100}, {1, 1, 0, 0}, true};
  PlotToPng(dir / "p.png", "t", "x", "y", {line, markers});
  const cv::Mat png = cv::imread((dir / "p.png").string());
  ASSERT_EQ(png.rows, 500);
  for (size_t i = 0; i < markers.x.size(); ++i) {
    const int col = 70 + static_cast<int>((markers.x[i] + 5) / 110.0 * 710);
    const bool upper = markers.y[i] > 0.5;
    int found = 0;
    for (int row = upper ? 40 : 245; row < (upper ? 245 : 450); ++row) found += png.at<cv::Vec3b>(row, col) == cv::Vec3b(14, 127, 255);
    EXPECT_GT(found, 0) << "marker " << i << " (column " << col << ") is hidden";
  }
}

TEST(TrainTest, AStepOnThreadsGivesTheGradientOfTheWholeBatchsGraph) {
  // The reference is the whole batch as one graph with one backward, in double precision; three
  // parts of 37 rays (12 / 12 / 13) on two threads must give the same loss, colours and gradient
  // of every parameter, the feature net's through the summed gradient of its maps.
  const fixtures::ThreadCount threads(2);
  for (const bool learn_features : {true, false}) {
    SCOPED_TRACE(learn_features ? "feature net learning" : "feature net frozen");
    fixtures::Fixture whole = fixtures::Build(3, torch::kFloat64), parts = fixtures::Build(3, torch::kFloat64);
    if (!learn_features) whole.sources.features = whole.sources.features.detach(), parts.sources.features = parts.sources.features.detach();
    RayBatch rays = fixtures::TargetRays(37, 1.0, torch::kFloat64);
    torch::manual_seed(3);
    rays.coarse_uniforms = torch::rand({37, 16}, torch::kFloat64);
    rays.fine_uniforms = torch::rand({37, 16}, torch::kFloat64);
    const torch::Tensor colours = torch::rand({37, 3}, torch::kFloat64);
    RenderOptions render;
    render.coarse_samples = render.fine_samples = 16;

    const RenderOutput out = RenderRays(whole.network, whole.sources, rays, render);
    const torch::Tensor loss = RenderLoss(out, colours);
    loss.backward();

    std::vector<torch::Tensor> per_ray;
    for (const auto& item : parts.network->named_parameters())
      if (item.key().rfind("feature_net.", 0) != 0) per_ray.push_back(item.value());
    const StepOutput step = StepOnThreads(parts.network, parts.sources, rays, colours, render, per_ray, 3);
    EXPECT_NEAR(step.loss.item<double>(), loss.item<double>(), 1e-12);
    EXPECT_TRUE(torch::allclose(step.rgb, out.best().rgb, 0, 1e-12));

    const auto reference = whole.network->named_parameters();
    int compared = 0, encoder_moved = 0;
    for (const auto& item : parts.network->named_parameters()) {
      const std::string& name = item.key();
      const torch::Tensor& p = item.value();
      const torch::Tensor& expected = reference[name].grad();
      const bool encoder = name.rfind("feature_net.", 0) == 0;
      if (encoder && !learn_features) {
        EXPECT_FALSE(expected.defined() || p.grad().defined()) << name;
        continue;
      }
      ASSERT_TRUE(expected.defined()) << name;
      ASSERT_TRUE(p.grad().defined()) << name;
      const double difference = (p.grad() - expected).abs().max().item<double>();
      EXPECT_TRUE(torch::allclose(p.grad(), expected, 1e-9, 1e-12)) << name << " differs by " << difference;
      encoder_moved += encoder && expected.abs().max().item<double>() > 0;
      ++compared;
    }
    EXPECT_GT(compared, 10);
    if (learn_features) {
      EXPECT_GT(encoder_moved, 0);  // the maps' gradient reached the feature net
    }
  }
}

TEST(TrainTest, StepsOnThreadsResumeExactly) {
  const fixtures::ThreadCount threads(2);
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "data/scene_a", 6, 64, 48, 1, 1);
  testing::WriteSyntheticLlffScene(dir / "data/scene_v", 4, 64, 48, 1, 3);
  auto run = [&](const char* out, int steps, bool resume, int step_threads) {
    TrainOptions o = TinyRun(dir / "data", dir / out, steps);
    o.resume = resume;
    o.step_threads = step_threads;
    return Train(o);
  };
  run("straight", 10, false, 0);  // 0: LibTorch's count, 2
  run("resumed", 5, false, 2);
  EXPECT_EQ(run("resumed", 10, true, 2).first_step, 5);
  run("one", 10, false, 1);
  const Checkpoint a = LoadCheckpoint(dir / "straight/latest.ckpt"), b = LoadCheckpoint(dir / "resumed/latest.ckpt");
  const Checkpoint one = LoadCheckpoint(dir / "one/latest.ckpt");
  EXPECT_EQ(a.meta["step_threads"], 2);
  EXPECT_EQ(one.meta["step_threads"], 1);
  double largest = 0;
  for (const auto& [name, tensor] : a.tensors) {
    EXPECT_TRUE(torch::equal(tensor, b.tensors.at(name))) << name << " differs after resuming";
    if (name.rfind("model/", 0) == 0) largest = std::max(largest, (tensor - one.tensors.at(name)).abs().max().item<double>());
  }
  // One graph on one thread trains the same run up to the rounding that Adam magnifies (its
  // step is at most lr = 5e-4 per parameter and step: 5e-3 over the 10 steps).
  EXPECT_LT(largest, 1e-3);
}

TEST(TrainTest, LazyImagesTrainExactlyAsLoadedOnes) {
  // Decoding each image when used gives the bytes an eager load holds, so the run is the same.
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "data/scene_a", 6, 96, 72, 1, 1);  // resized to 64 x 48 on load
  testing::WriteSyntheticLlffScene(dir / "data/scene_v", 4, 64, 48, 1, 3);
  const TrainingScene eager = LoadTrainingScene(dir / "data/scene_a", 64), lazy = LoadTrainingScene(dir / "data/scene_a", 64, true);
  ASSERT_EQ(eager.views.size(), lazy.views.size());
  for (size_t i = 0; i < eager.views.size(); ++i) {
    EXPECT_FALSE(lazy.views[i].image.defined());
    EXPECT_TRUE(torch::equal(ViewImage(lazy.views[i]), eager.views[i].image));
    EXPECT_EQ(lazy.views[i].camera.fx, eager.views[i].camera.fx);
    EXPECT_EQ(lazy.views[i].camera.width, 64);
  }
  Train(TinyRun(dir / "data", dir / "eager", 6));
  TrainOptions o = TinyRun(dir / "data", dir / "lazy", 6);
  o.lazy_images = true;
  Train(o);
  const Checkpoint a = LoadCheckpoint(dir / "eager/latest.ckpt"), b = LoadCheckpoint(dir / "lazy/latest.ckpt");
  for (const auto& [name, tensor] : a.tensors) EXPECT_TRUE(torch::equal(tensor, b.tensors.at(name))) << name;
  // A lazy scene whose file changed size under it is refused when the view is used.
  testing::WriteSyntheticLlffScene(dir / "data/scene_c", 4, 96, 72, 1, 4);
  const TrainingScene changed = LoadTrainingScene(dir / "data/scene_c", 64, true);
  testing::WriteSyntheticLlffScene(dir / "other", 4, 80, 60, 1, 4);
  fs::copy_file(dir / "other/images/" / fs::path(changed.views[2].source_image).filename(), changed.views[2].source_image,
                fs::copy_options::overwrite_existing);
  testing::ExpectError([&] { ViewImage(changed.views[2]); }, "image size differs");
}

TEST(TrainTest, APngDamagedAfterItsHeaderIsRefusedWhenDecoded) {
  // Training scenes are read with ImageCheck::kHeader: the damage shows when the image is decoded,
  // which an eager load does for every image and a lazy one for the view a step uses.
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 4, 64, 48, 1, 2);
  const fs::path damaged = dir / "scene/images/img_002.png";
  ASSERT_TRUE(fs::exists(damaged));
  const std::string bytes = ReadFile(damaged);
  testing::WriteBytes(damaged, bytes.substr(0, bytes.size() / 2));
  testing::ExpectError([&] { ReadAnyScene(dir / "scene"); }, damaged.string());  // the default check decodes
  testing::ExpectError([&] { LoadTrainingScene(dir / "scene", 64); }, damaged.string());
  const TrainingScene lazy = LoadTrainingScene(dir / "scene", 64, true);
  ASSERT_EQ(lazy.views.size(), 4u);
  EXPECT_EQ(ViewImage(lazy.views[1]).size(2), 64);
  testing::ExpectError([&] { ViewImage(lazy.views[2]); }, damaged.string());
}

TEST(TrainTest, DataFractionDrawsFromBothListsAndNeedsBoth) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "data/scene_a", 6, 64, 48, 1, 1);
  testing::WriteSyntheticLlffScene(dir / "data/scene_v", 4, 64, 48, 1, 3);
  testing::WriteSyntheticLlffScene(dir / "extra/scene_e", 6, 64, 48, 1, 5);
  TrainOptions o = TinyRun(dir / "data", dir / "only_data", 2);
  o.data_fraction = 0.5;
  testing::ExpectError([&] { Train(o); }, "--data-fraction");
  // With both lists the run trains, and differs from the uniform draw's run over the same scenes.
  o.extra_scenes = {(dir / "extra/scene_e").string()};
  o.out = (dir / "fraction").string();
  o.steps = 6;
  Train(o);
  TrainOptions uniform = o;
  uniform.data_fraction = 0;
  uniform.out = (dir / "uniform").string();
  Train(uniform);
  const Checkpoint a = LoadCheckpoint(dir / "fraction/latest.ckpt"), b = LoadCheckpoint(dir / "uniform/latest.ckpt");
  EXPECT_EQ(a.meta["options"]["data_fraction"], 0.5);
  EXPECT_FALSE(torch::equal(a.tensors.at("model/density_mlp.6.weight"), b.tensors.at("model/density_mlp.6.weight")));
  o.data_fraction = 1;
  EXPECT_THROW(o.Check(), Error);
}

TEST(TrainTest, RefusesToOverwriteARunAndToTrainOnEvaluationScenes) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "data/scene_a", 4, 64, 48, 1);
  Train(TinyRun(dir / "data", dir / "run", 2));
  EXPECT_THROW(Train(TinyRun(dir / "data", dir / "run", 4)), Error);
  testing::WriteSyntheticLlffScene(dir / "eval/fern", 4, 64, 48, 1);
  TrainOptions o = TinyRun(dir / "eval", dir / "run2", 2);
  try {
    Train(o);
    FAIL() << "trained on a scene named fern";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("evaluation scenes"), std::string::npos) << e.what();
  }
}

TEST(TrainTest, SamplePixelsPicksThePixelCentresAndColoursOfTheFlatIndices) {
  TrainingView view;
  view.image = torch::randint(256, {3, 5, 7}, torch::kUInt8);
  const torch::Tensor pick = torch::tensor({0, 6, 7, 34, 20}, torch::kLong);
  const PixelSample s = SamplePixels(view, pick);
  EXPECT_TRUE(torch::equal(s.pixels, AllPixels(7, 5).index_select(0, pick)));
  EXPECT_TRUE(torch::equal(s.colours, ToFloatImage(view.image).permute({1, 2, 0}).reshape({-1, 3}).index_select(0, pick)));
  EXPECT_EQ(s.pixels[3][0].item<float>(), 6.5f);  // index 34 = row 4, column 6
  EXPECT_EQ(s.pixels[3][1].item<float>(), 4.5f);
}

TEST(TrainTest, AMirroredViewSeesTheReflectedWorldAtTheFlippedPixel) {
  // Reference: a world point placed by unprojecting a pixel of the original camera, reflected in
  // x = 0 by hand, must project to the pixel flipped left to right in the mirrored camera, and the
  // mirrored image holds the original's pixel columns in reverse order.
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 4, 64, 48, 1, 7);
  const TrainingScene scene = LoadTrainingScene(dir / "scene", 64, true);
  TrainingView view = scene.views[2];
  view.camera.cx = 27.3;  // off centre, so that cx -> width - cx shows
  view.tensors = ToTensors(view.camera, view.cam_from_world);
  const TrainingView m = MirroredView(view);
  const int w = view.camera.width, h = view.camera.height;
  const torch::Tensor image = ViewImage(view);
  ASSERT_TRUE(m.image.defined());
  for (int c = 0; c < w; ++c) EXPECT_TRUE(torch::equal(m.image.select(2, w - 1 - c), image.select(2, c))) << c;
  EXPECT_NEAR(m.cam_from_world.rotation.determinant(), 1.0, 1e-12);
  std::mt19937 random(3);
  std::uniform_real_distribution<double> unit(0, 1);
  for (int i = 0; i < 50; ++i) {
    const Eigen::Vector2d pixel(unit(random) * w, unit(random) * h);
    const double depth = 0.5 + 5 * unit(random);
    const Eigen::Vector3d x = view.cam_from_world.rotation.transpose() * (depth * view.camera.Unproject(pixel)) + view.cam_from_world.centre;
    const Eigen::Vector3d reflected(-x.x(), x.y(), x.z());
    const Eigen::Vector3d in_mirror = m.cam_from_world * reflected;
    EXPECT_NEAR(in_mirror.z(), depth, 1e-9);
    const Eigen::Vector2d seen = m.camera.Project(in_mirror);
    EXPECT_NEAR(seen.x(), w - pixel.x(), 1e-9);
    EXPECT_NEAR(seen.y(), pixel.y(), 1e-9);
    // The training rays through the flipped pixel reach the reflected point at the same depth.
    const RayBatch rays = PixelRays(m.tensors, torch::tensor({{static_cast<float>(w - pixel.x()), static_cast<float>(pixel.y())}}), 1, 2);
    const torch::Tensor at = rays.origins[0] + depth * rays.directions[0];
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(at[k].item<double>(), reflected[k], 2e-4 * (1 + std::abs(reflected[k])));
  }
  // Reflecting twice gives the view back.
  const TrainingView twice = MirroredView(m);
  EXPECT_TRUE(torch::equal(twice.image, image));
  EXPECT_NEAR(twice.camera.cx, view.camera.cx, 1e-12);
  EXPECT_TRUE(twice.cam_from_world.rotation == view.cam_from_world.rotation);
  EXPECT_TRUE(twice.cam_from_world.centre == view.cam_from_world.centre);
}

// Trains `o` (10 steps) into dir/straight, and 5 steps plus 5 resumed into dir/resumed; expects the
// two checkpoints equal tensor for tensor and returns the straight one.
Checkpoint TrainStraightAndResumed(const TrainOptions& o, const fs::path& dir) {
  TrainOptions straight = o;
  straight.out = (dir / "straight").string();
  straight.steps = 10;
  Train(straight);
  TrainOptions first = straight;
  first.out = (dir / "resumed").string();
  first.steps = 5;
  Train(first);
  TrainOptions rest = first;
  rest.steps = 10;
  rest.resume = true;
  Train(rest);
  Checkpoint a = LoadCheckpoint(dir / "straight/latest.ckpt");
  const Checkpoint b = LoadCheckpoint(dir / "resumed/latest.ckpt");
  for (const auto& [name, tensor] : a.tensors) EXPECT_TRUE(torch::equal(tensor, b.tensors.at(name))) << name << " differs after resuming";
  return a;
}

// A tiny run over dir/data: scene_a with `views` views to train on, scene_v held back.
TrainOptions TinyRunOnTwoScenes(const fs::path& dir, int views) {
  testing::WriteSyntheticLlffScene(dir / "data/scene_a", views, 64, 48, 1, 1);
  testing::WriteSyntheticLlffScene(dir / "data/scene_v", 4, 64, 48, 1, 3);
  return TinyRun(dir / "data", dir / "straight", 10);
}

TEST(TrainTest, MirroredStepsChangeTheRunAndResumeExactly) {
  testing::TempDir dir;
  TrainOptions o = TinyRunOnTwoScenes(dir.path(), 6);
  o.mirror = 0.5;
  const Checkpoint a = TrainStraightAndResumed(o, dir.path());
  TrainOptions plain = o;
  plain.mirror = 0;
  plain.out = (dir / "plain").string();
  Train(plain);
  const Checkpoint c = LoadCheckpoint(dir / "plain/latest.ckpt");
  EXPECT_EQ(a.meta["options"]["mirror"], 0.5);
  EXPECT_FALSE(torch::equal(a.tensors.at("model/density_mlp.6.weight"), c.tensors.at("model/density_mlp.6.weight")));
  o.mirror = 1.5;
  EXPECT_THROW(o.Check(), Error);
}

TEST(TrainTest, SourcesComeFromTheTwoVNearestOrAWiderPoolWhenAsked) {
  // Thirty forward-facing views on a line, one unit apart: the k·V nearest to view 15 are the
  // views within k·V/2 units of it, so the pool a draw came from shows in its farthest source.
  TrainingScene scene;
  for (int i = 0; i < 30; ++i) {
    TrainingView v;
    v.cam_from_world.centre = Eigen::Vector3d(i, 0, 0);
    scene.views.push_back(v);
  }
  const int target = 15, count = 3;
  auto farthest = [&](const std::vector<int>& sources) {
    int d = 0;
    for (int s : sources) {
      EXPECT_NE(s, target);
      d = std::max(d, std::abs(s - target));
    }
    return d;
  };
  // pool_factor_max 2 reproduces the draw made before the option: the 6 nearest, a permutation.
  at::Generator a = at::detail::createCPUGenerator(7), b = at::detail::createCPUGenerator(7);
  for (int step = 0; step < 50; ++step) {
    const std::vector<int> drawn = DrawSources(scene, target, count, 2, a);
    const std::vector<int> nearest = {14, 16, 13, 17, 12, 18};  // by distance, ties to the lower index
    const torch::Tensor order = torch::randperm(6, b, torch::kLong);
    for (int i = 0; i < count; ++i) EXPECT_EQ(drawn[i], nearest[order[i].item<int64_t>()]);
  }
  // pool_factor_max 4: pools of 6, 9 and 12 views, so sources up to 6 units away, and the wider
  // pools drawn about two times in three.
  std::map<int, int> widest;
  for (int step = 0; step < 600; ++step) {
    const std::vector<int> drawn = DrawSources(scene, target, count, 4, a);
    EXPECT_EQ(std::set<int>(drawn.begin(), drawn.end()).size(), static_cast<size_t>(count));
    ++widest[farthest(drawn)];
  }
  EXPECT_LE(widest.rbegin()->first, 6);
  int beyond = 0;
  for (const auto& [d, n] : widest) beyond += d > 3 ? n : 0;
  // A source lies beyond the 6 nearest with probability 1 - C(6,3)/C(9,3) from a pool of 9 and
  // 1 - C(6,3)/C(12,3) from one of 12, each pool a third of the steps: (0.762 + 0.909) / 3 = 0.557.
  EXPECT_NEAR(beyond / 600.0, 0.557, 0.07);
  // Fewer views than the pool: every other view is a candidate.
  TrainingScene small;
  small.views.assign(scene.views.begin(), scene.views.begin() + 4);
  const std::vector<int> all = DrawSources(small, 0, 3, 4, a);
  EXPECT_EQ(std::set<int>(all.begin(), all.end()), (std::set<int>{1, 2, 3}));
}

TEST(TrainTest, AWiderSourcePoolIsRecordedAndResumesExactly) {
  testing::TempDir dir;
  TrainOptions o = TinyRunOnTwoScenes(dir.path(), 12);
  o.pool_factor_max = 4;
  const Checkpoint a = TrainStraightAndResumed(o, dir.path());
  EXPECT_EQ(a.meta["options"]["pool_factor_max"], 4);
  o.pool_factor_max = 1;
  EXPECT_THROW(o.Check(), Error);
}

// --min/max-samples: each step renders with a count drawn from the range (the network has 6 + 4),
// the run differs from one with the network's counts, it is recorded and it resumes exactly.
TEST(TrainTest, StepsWithDrawnSampleCountsStayInTheirRangeAndResumeExactly) {
  testing::TempDir dir;
  TrainOptions o = TinyRunOnTwoScenes(dir.path(), 6);
  o.min_samples = 3;
  o.max_samples = 9;
  const Checkpoint a = TrainStraightAndResumed(o, dir.path());
  EXPECT_EQ(a.meta["options"]["min_samples"], 3);
  EXPECT_EQ(a.meta["options"]["max_samples"], 9);
  TrainOptions drawn = o;
  drawn.out = (dir / "drawn").string();
  const TrainSummary counted = Train(drawn);
  int steps = 0;
  for (const auto& [count, n] : counted.coarse_sample_counts) {
    EXPECT_GE(count, 3);
    EXPECT_LE(count, 9);
    steps += n;
  }
  EXPECT_EQ(steps, 10);
  EXPECT_GE(counted.coarse_sample_counts.size(), 3u) << "ten draws from seven counts should give at least three of them";
  TrainOptions plain = o;
  plain.min_samples = plain.max_samples = 0;
  plain.out = (dir / "plain").string();
  const TrainSummary own = Train(plain);
  ASSERT_EQ(own.coarse_sample_counts.size(), 1u);
  EXPECT_EQ(own.coarse_sample_counts.begin()->first, 6);
  EXPECT_FALSE(torch::equal(a.tensors.at("model/density_mlp.6.weight"),
                            LoadCheckpoint(dir / "plain/latest.ckpt").tensors.at("model/density_mlp.6.weight")));
  o.min_samples = 1;
  EXPECT_THROW(o.Check(), Error);
  o.min_samples = 10;
  EXPECT_THROW(o.Check(), Error);
}

// --feature-scale 2: the feature net sees the sources enlarged (maps of H/2 of the image), the
// gradient reaches it through the resize, the run differs from one at scale 1 and resumes exactly.
TEST(TrainTest, EnlargedSourcesGiveFinerFeatureMapsThatLearnAndResume) {
  testing::TempDir dir;
  TrainOptions o = TinyRunOnTwoScenes(dir.path(), 6);
  const TrainingScene scene = LoadTrainingScene(dir / "data/scene_a", 400);
  torch::manual_seed(0);
  Network network(o.network);
  const SourceViews one = EncodeSources(network, scene, {0, 1}), two = EncodeSources(network, scene, {0, 1}, 2);
  EXPECT_EQ(one.features.size(2) * 2, two.features.size(2));
  EXPECT_EQ(one.features.size(3) * 2, two.features.size(3));
  EXPECT_EQ(two.images.size(2), scene.height());  // the colours stay at the scene's size
  two.features.sum().backward();
  const torch::Tensor grad = network->feature_net->parameters().front().grad();
  ASSERT_TRUE(grad.defined());
  EXPECT_GT(grad.abs().sum().item<double>(), 0);

  o.feature_scale = 2;
  const Checkpoint a = TrainStraightAndResumed(o, dir.path());
  EXPECT_EQ(a.meta["options"]["feature_scale"], 2.0);
  TrainOptions plain = o;
  plain.feature_scale = 1;
  plain.out = (dir / "plain").string();
  Train(plain);
  const Checkpoint c = LoadCheckpoint(dir / "plain/latest.ckpt");
  EXPECT_FALSE(torch::equal(a.tensors.at("model/density_mlp.6.weight"), c.tensors.at("model/density_mlp.6.weight")));
  o.feature_scale = 0;
  EXPECT_THROW(o.Check(), Error);
}

TEST(TrainTest, CompositedBackgroundsChangeOnlyScenesThatHaveOneAndResume) {
  testing::TempDir dir;
  TrainOptions o = TinyRunOnTwoScenes(dir.path(), 6);
  auto density_weight = [](const fs::path& run) { return LoadCheckpoint(run / "latest.ckpt").tensors.at("model/density_mlp.6.weight"); };
  // Forward-facing LLFF scenes have no background: compositing one adds nothing, bit for bit.
  TrainOptions plain = o, composited = o;
  plain.out = (dir / "plain").string();
  composited.out = (dir / "composited").string();
  composited.composite_background = true;
  Train(plain);
  Train(composited);
  EXPECT_TRUE(torch::equal(density_weight(plain.out), density_weight(composited.out)));
  EXPECT_TRUE(LoadCheckpoint(dir / "composited/latest.ckpt").config.composite_background);
  EXPECT_FALSE(LoadCheckpoint(dir / "plain/latest.ckpt").config.composite_background);

  // A generated object scene (Blender format, white under its alpha) changes the run.
  SynthOptions s;
  s.seed = 2, s.kind = "object", s.out = (dir / "objects/object").string(), s.views = 8, s.width = 48, s.height = 48;
  Synthesize(s);
  ASSERT_EQ(LoadTrainingScene(s.out, 48).background, (std::array<float, 3>{1, 1, 1}));
  o.extra_scenes = {s.out};
  o.composite_background = true;
  const Checkpoint a = TrainStraightAndResumed(o, dir.path());
  EXPECT_TRUE(a.config.composite_background);
  EXPECT_EQ(a.meta["options"]["composite_background"], true);
  plain = o;
  plain.composite_background = false;
  plain.out = (dir / "plain_objects").string();
  Train(plain);
  EXPECT_FALSE(torch::equal(a.tensors.at("model/density_mlp.6.weight"), density_weight(plain.out)));

  // A run from other weights (--init) takes their configuration and this switch.
  TrainOptions branch = plain;
  branch.out = (dir / "branch").string();
  branch.init_checkpoint = (dir / "plain_objects/latest.ckpt").string();
  branch.composite_background = true;
  branch.steps = 2;
  Train(branch);
  EXPECT_TRUE(LoadCheckpoint(dir / "branch/latest.ckpt").config.composite_background);
}

TEST(TrainTest, FrozenFeaturesKeepTheirWeightsWhileTheRestLearnsAndResumes) {
  testing::TempDir dir;
  TrainOptions o = TinyRunOnTwoScenes(dir.path(), 6);
  o.freeze_features = true;
  const Checkpoint a = TrainStraightAndResumed(o, dir.path());
  // The run's starting weights: the same seed, the same construction.
  torch::manual_seed(o.seed);
  Network fresh(o.network);
  int frozen = 0, moved = 0;
  for (const auto& p : fresh->named_parameters()) {
    const bool same = torch::equal(p.value(), a.tensors.at("model/" + p.key()));
    if (p.key().rfind("feature_net.", 0) == 0) {
      EXPECT_TRUE(same) << p.key() << " changed though frozen";
      EXPECT_FALSE(a.tensors.count("adam/" + p.key() + "/exp_avg")) << p.key();
      ++frozen;
    } else {
      moved += !same;
    }
  }
  EXPECT_GT(frozen, 10);
  EXPECT_GT(moved, 10);  // view fusion, ray attention, density and colour heads all trained
  EXPECT_EQ(a.meta["options"]["freeze_features"], true);
}

// --learn: the modules it names learn (each of their parameters moves) and nothing else does; the
// feature net, not named, is frozen with its maps kept; the run resumes bit for bit; a name that is
// no module of the network is refused with the names that are.
TEST(TrainTest, LearnTrainsOnlyTheNamedModulesAndResumes) {
  testing::TempDir dir;
  TrainOptions o = TinyRunOnTwoScenes(dir.path(), 6);
  o.learn = "color_in,color_mlp,class_token";
  const Checkpoint a = TrainStraightAndResumed(o, dir.path());
  torch::manual_seed(o.seed);
  Network fresh(o.network);
  int learned = 0, kept = 0;
  for (const auto& p : fresh->named_parameters()) {
    const std::string& name = p.key();
    const bool named = name.rfind("color_in.", 0) == 0 || name.rfind("color_mlp.", 0) == 0 || name == "class_token";
    const bool same = torch::equal(p.value(), a.tensors.at("model/" + name));
    EXPECT_EQ(same, !named) << name;
    EXPECT_EQ(a.tensors.count("adam/" + name + "/exp_avg") == 1, named) << name;
    (named ? learned : kept) += 1;
  }
  EXPECT_EQ(learned, 2 + 4 + 1);  // color_in and color_mlp's two linear layers: weights and biases; the class token
  EXPECT_GT(kept, 20);
  EXPECT_EQ(a.meta["options"]["learn"], o.learn);
  TrainOptions maps = o;
  maps.out = (dir / "maps").string();
  maps.steps = 12;
  EXPECT_LE(Train(maps).feature_maps_encoded, 6);  // frozen: each of scene_a's views encoded once at most
  TrainOptions wrong = o;
  wrong.out = (dir / "wrong").string();
  wrong.learn = "color_in,colour_mlp";
  testing::ExpectError([&] { Train(wrong); }, "no module 'colour_mlp'");
}

TEST(TrainTest, FrozenFeatureMapsAreEncodedOncePerViewAndTrainAsMapsEncodedEveryStep) {
  testing::TempDir dir;
  TrainOptions kept = TinyRunOnTwoScenes(dir.path(), 6);
  kept.freeze_features = true;
  kept.mirror = 0.5;  // a mirrored view has a map of its own
  kept.steps = 12;
  TrainOptions encoded = kept;
  encoded.out = (dir / "encoded").string();
  encoded.frozen_maps_bytes = 0;
  TrainOptions unfrozen = kept;
  unfrozen.out = (dir / "unfrozen").string();
  unfrozen.freeze_features = false;
  const TrainSummary a = Train(kept), b = Train(encoded), c = Train(unfrozen);
  // scene_a's 6 views, plain and mirrored, at most once each; every step encodes its 2-4 sources.
  EXPECT_GE(a.feature_maps_encoded, 1);
  EXPECT_LE(a.feature_maps_encoded, 12);
  EXPECT_GE(b.feature_maps_encoded, 2 * 12);
  EXPECT_EQ(b.feature_maps_encoded, c.feature_maps_encoded);  // the same draws
  const Checkpoint ca = LoadCheckpoint(dir / "straight/latest.ckpt"), cb = LoadCheckpoint(dir / "encoded/latest.ckpt");
  int compared = 0;
  for (const auto& [name, tensor] : ca.tensors)
    if (name.rfind("model/", 0) == 0 || name.rfind("adam/", 0) == 0) {
      EXPECT_TRUE(torch::equal(tensor, cb.tensors.at(name))) << name;
      ++compared;
    }
  EXPECT_GT(compared, 20);
  EXPECT_EQ(a.last_psnr, b.last_psnr);
  kept.frozen_maps_bytes = -1;
  EXPECT_THROW(kept.Check(), Error);
}

TEST(TrainTest, InitAdamCarriesTheBaseRunsMomentsOnlyForWhatStillLearns) {
  testing::TempDir dir;
  TrainOptions base = TinyRunOnTwoScenes(dir.path(), 6);
  base.steps = 10;
  Train(base);  // dir/straight/latest.ckpt: weights and Adam's state at step 10
  const std::string p = "density_mlp.6.weight", f = "feature_net.";
  const Checkpoint b = LoadCheckpoint(dir / "straight/latest.ckpt");
  ASSERT_EQ(b.tensors.at("adam/" + p + "/step").item<int64_t>(), 10);

  auto branch = [&](const std::string& name, bool init_adam, bool freeze) {
    TrainOptions o = TinyRun(dir / "data", dir / name, 3);
    o.init_checkpoint = (dir / "straight/latest.ckpt").string();
    o.init_adam = init_adam;
    o.freeze_features = freeze;
    Train(o);
    return LoadCheckpoint(dir / name / "latest.ckpt");
  };
  const Checkpoint carried = branch("carried", true, false), fresh = branch("fresh", false, false),
                   frozen = branch("frozen", true, true);
  // Adam's step counts on from the base run's 10 (its bias correction and moments with it).
  EXPECT_EQ(carried.tensors.at("adam/" + p + "/step").item<int64_t>(), 13);
  EXPECT_EQ(fresh.tensors.at("adam/" + p + "/step").item<int64_t>(), 3);
  EXPECT_EQ(frozen.tensors.at("adam/" + p + "/step").item<int64_t>(), 13);
  // The second moments decay from the base's by beta2 = 0.999 per step; fresh ones start at zero.
  const torch::Tensor v0 = b.tensors.at("adam/" + p + "/exp_avg_sq");
  EXPECT_TRUE(torch::all(carried.tensors.at("adam/" + p + "/exp_avg_sq") >= v0 * std::pow(0.999, 3) * (1 - 1e-6)).item<bool>());
  EXPECT_FALSE(torch::equal(carried.tensors.at("model/" + p), fresh.tensors.at("model/" + p)));
  // A frozen feature net takes none of the base's moments for its weights.
  int frozen_states = 0, base_states = 0;
  for (const auto& [name, tensor] : frozen.tensors) frozen_states += name.rfind("adam/" + f, 0) == 0;
  for (const auto& [name, tensor] : b.tensors) base_states += name.rfind("adam/" + f, 0) == 0;
  EXPECT_EQ(frozen_states, 0);
  EXPECT_GT(base_states, 10);
  EXPECT_EQ(carried.meta["options"]["init_adam"], true);
  TrainOptions no_init = base;
  no_init.init_adam = true;
  EXPECT_THROW(no_init.Check(), Error);
}

TEST(CheckpointTest, RoundTripsAndRejectsDamage) {
  testing::TempDir dir;
  NetworkConfig config = TinyRun(dir.path(), dir.path(), 1).network;
  config.fusion = "mha";
  config.use_class_token = false;
  Network network(config);
  Checkpoint c;
  PutWeights(network, &c);
  c.meta = {{"step", 7}};
  c.tensors["extra/int"] = torch::arange(5, torch::kInt64);
  SaveCheckpoint(c, dir / "a.ckpt");
  const Checkpoint back = LoadCheckpoint(dir / "a.ckpt");
  EXPECT_EQ(back.config.fusion, "mha");
  EXPECT_FALSE(back.config.use_class_token);
  EXPECT_EQ(back.meta["step"], 7);
  EXPECT_TRUE(torch::equal(back.tensors.at("extra/int"), c.tensors.at("extra/int")));
  Network loaded = NetworkFromCheckpoint(back, "a.ckpt");
  for (const auto& p : network->named_parameters()) EXPECT_TRUE(torch::equal(p.value(), loaded->named_parameters()[p.key()]));

  const std::string bytes = ReadFile(dir / "a.ckpt");
  auto expect_rejected = [&](const std::string& damaged, const std::string& mention) {
    testing::WriteBytes(dir / "bad.ckpt", damaged);
    try {
      LoadCheckpoint(dir / "bad.ckpt");
      ADD_FAILURE() << "accepted: " << mention;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(mention), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("bad.ckpt"), std::string::npos) << e.what();
    }
  };
  expect_rejected("", "bad magic");
  expect_rejected("PK\x03\x04 zip archive from torch::save", "bad magic");
  expect_rejected(bytes.substr(0, bytes.size() - 10), "truncated");
  expect_rejected(bytes.substr(0, 40), "truncated");
  std::string version = bytes;
  const size_t at = version.find("\"version\":1");
  ASSERT_NE(at, std::string::npos);
  version.replace(at, 11, "\"version\":9");
  expect_rejected(version, "version 9");
  // Weights for a different architecture are refused with the parameter's name.
  NetworkConfig other = config;
  other.density_hidden = 12;
  Network wrong(other);
  EXPECT_THROW(GetWeights(back, wrong, "a.ckpt"), Error);
}

TEST(CheckpointTest, ConfigFieldsAddedLaterDefaultToWhatOlderWeightsWereTrainedWith) {
  NetworkConfig config;
  config.composite_background = true;
  nlohmann::json j = ConfigToJson(config);
  EXPECT_TRUE(ConfigFromJson(j, "c").composite_background);
  j.erase("composite_background");
  EXPECT_FALSE(ConfigFromJson(j, "c").composite_background);
  j.erase("fusion_dim");  // a field every checkpoint has had
  testing::ExpectError([&] { ConfigFromJson(j, "c.ckpt"); }, "c.ckpt: network config has no 'fusion_dim'");
  // The shipped weights predate the field: they composite nothing, as they were trained.
  const Checkpoint shipped = LoadCheckpoint(fs::path(SPARSENVS_SOURCE_DIR) / "examples/weights/default/latest.ckpt");
  EXPECT_FALSE(shipped.config.composite_background);
}

TEST(CheckpointTest, AveragedWeightsAreTheWeightedMeanOfOneNetworksCheckpoints) {
  const NetworkConfig config = fixtures::TinyConfig();
  auto checkpoint = [&](int seed) {
    torch::manual_seed(seed);
    Network network(config);
    Checkpoint c;
    PutWeights(network, &c);
    for (auto& [name, tensor] : c.tensors) tensor = torch::randn_like(tensor);  // no zero-initialised biases shared by both
    c.meta = {{"step", 100 * seed}};
    c.tensors["adam/density_mlp.0.weight/exp_avg"] = torch::ones({2});
    c.tensors["model/extra_count"] = torch::arange(3, torch::kInt64);
    return c;
  };
  const Checkpoint a = checkpoint(1), b = checkpoint(2);
  const Checkpoint mean = AverageCheckpoints({a, b}, {"a.ckpt", "b.ckpt"}, {1, 3});
  int compared = 0;
  for (const auto& [name, tensor] : a.tensors) {
    if (name.rfind("model/", 0) != 0) {
      EXPECT_FALSE(mean.tensors.count(name)) << name << ": only the weights are averaged";
      continue;
    }
    const torch::Tensor& got = mean.tensors.at(name);
    EXPECT_EQ(got.scalar_type(), tensor.scalar_type()) << name;
    if (name == "model/extra_count") {
      EXPECT_TRUE(torch::equal(got, tensor));
      continue;
    }
    // The reference in fp64: (a + 3 b) / 4, rounded once to float.
    const torch::Tensor expected = ((tensor.to(torch::kDouble) + 3.0 * b.tensors.at(name).to(torch::kDouble)) / 4.0).to(torch::kFloat);
    EXPECT_TRUE(torch::equal(got, expected)) << name;
    ASSERT_FALSE(torch::equal(tensor, b.tensors.at(name))) << name << ": the two networks must differ for the test to mean something";
    ++compared;
  }
  EXPECT_GT(compared, 20);
  EXPECT_TRUE(HasAdamState(a));
  EXPECT_FALSE(HasAdamState(mean));
  ASSERT_EQ(mean.meta["averaged_from"].size(), 2u);
  EXPECT_EQ(mean.meta["averaged_from"][1]["file"], "b.ckpt");
  EXPECT_EQ(mean.meta["averaged_from"][1]["step"], 200);
  EXPECT_DOUBLE_EQ(mean.meta["averaged_from"][1]["weight"].get<double>(), 0.75);
  EXPECT_EQ(WeightsProvenance(mean), "the mean of 2 checkpoints");
  EXPECT_EQ(WeightsProvenance(b), "step 200");
  // The mean of a checkpoint with itself is that checkpoint, bit for bit, and it loads as a network.
  const Checkpoint same = AverageCheckpoints({a, a, a}, {"a.ckpt", "a.ckpt", "a.ckpt"});
  for (const auto& [name, tensor] : same.tensors) EXPECT_TRUE(torch::equal(tensor, a.tensors.at(name))) << name;
  Network loaded = NetworkFromCheckpoint(mean, "mean");
  EXPECT_TRUE(torch::equal(loaded->named_parameters()["density_mlp.0.weight"], mean.tensors.at("model/density_mlp.0.weight")));

  // How the weights render may differ: the average renders as the first checkpoint does, and says so.
  Checkpoint composited = checkpoint(3);
  composited.config.composite_background = true;
  composited.config.fine_samples = 8;
  const Checkpoint mixed = AverageCheckpoints({a, composited}, {"a.ckpt", "c.ckpt"});
  EXPECT_FALSE(mixed.config.composite_background);
  EXPECT_EQ(mixed.config.fine_samples, a.config.fine_samples);
  EXPECT_EQ(mixed.meta["config_kept_from_first"], nlohmann::json({{"composite_background", false}, {"fine_samples", 16}}));
  EXPECT_FALSE(mean.meta.contains("config_kept_from_first"));

  // Different networks, different tensors and bad weights are refused with the file that differs.
  Checkpoint wider = checkpoint(3);
  wider.config.density_hidden = 24;
  testing::ExpectError([&] { AverageCheckpoints({a, wider}, {"a.ckpt", "w.ckpt"}); },
                       "w.ckpt: network config 'density_hidden' is 24, a.ckpt has 16");
  Checkpoint missing = checkpoint(3);
  missing.tensors.erase("model/density_mlp.0.weight");
  testing::ExpectError([&] { AverageCheckpoints({a, missing}, {"a.ckpt", "m.ckpt"}); }, "m.ckpt: has no tensor 'model/density_mlp.0.weight'");
  Checkpoint extra = checkpoint(3);
  extra.tensors["model/surplus"] = torch::zeros({1});
  testing::ExpectError([&] { AverageCheckpoints({a, extra}, {"a.ckpt", "e.ckpt"}); }, "e.ckpt: tensor 'model/surplus' is not in a.ckpt");
  Checkpoint reshaped = checkpoint(3);
  reshaped.tensors["model/density_mlp.0.weight"] = reshaped.tensors["model/density_mlp.0.weight"].flatten();
  testing::ExpectError([&] { AverageCheckpoints({a, reshaped}, {"a.ckpt", "r.ckpt"}); }, "r.ckpt: tensor 'model/density_mlp.0.weight'");
  Checkpoint counted = checkpoint(3);
  counted.tensors["model/extra_count"] = torch::arange(1, 4, torch::kInt64);
  testing::ExpectError([&] { AverageCheckpoints({a, counted}, {"a.ckpt", "c.ckpt"}); }, "c.ckpt: tensor 'model/extra_count' is not a float and differs");
  testing::ExpectError([&] { AverageCheckpoints({a, b}, {"a.ckpt", "b.ckpt"}, {1, -1}); }, "weight -1");
  testing::ExpectError([&] { AverageCheckpoints({a, b}, {"a.ckpt", "b.ckpt"}, {0, 0}); }, "sum to zero");
  testing::ExpectError([&] { AverageCheckpoints({a, b}, {"a.ckpt", "b.ckpt"}, {1}); }, "1 weights for 2 checkpoints");
}

// The experiment checkpoints the default's lineage passed through left the tree (docs/experiments.md
// says where git keeps them). Where one is back in its folder, the checks below also compare it
// tensor for tensor; without it they check what the shipped files' headers record.
const fs::path kExperiments = "examples/weights/experiments";

std::optional<Checkpoint> LoadIfPresent(const fs::path& path) {
  if (!fs::exists(path)) return std::nullopt;
  return LoadCheckpoint(path);
}

TEST(CheckpointTest, TheShippedAverageIsTheMeanOfTheCheckpointsItNames) {
  // examples/weights/AVERAGE_COMMAND.sh wrote it from the step-20001 run and five branches of it.
  const fs::path root(SPARSENVS_SOURCE_DIR);
  const Checkpoint shipped = LoadCheckpoint(root / "examples/weights/default/averaged.ckpt");
  const Checkpoint start = LoadCheckpoint(root / "examples/weights/default/latest.ckpt");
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
    if (files.size() > 1) EXPECT_EQ(fs::path(files.back()).parent_path().parent_path(), kExperiments) << files.back();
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

TEST(CheckpointTest, TheRayPositionWeightsAreTheirBranchOfTheAverageAtItsStep) {
  // examples/weights/DEFAULT_COMMAND.sh: the averaged weights grown with a 6-frequency position code,
  // trained 6005 steps by one branch, on to 16000 by a copy of it, and copied.
  const fs::path root(SPARSENVS_SOURCE_DIR);
  const Checkpoint ray_position = LoadCheckpoint(root / "examples/weights/default/ray_position.ckpt");
  const Checkpoint averaged = LoadCheckpoint(root / "examples/weights/default/averaged.ckpt");
  Growth growth;
  growth.ray_position_frequencies = 6;
  EXPECT_EQ(ConfigToJson(ray_position.config), ConfigToJson(GrownConfig(averaged.config, growth, "averaged.ckpt")));
  ExpectCopyOfBranch(ray_position, "ray_position_long", 16000);
}

// Whether `copy` is `branch`'s checkpoint at `step`, trained from `init` with its network unchanged.
void ExpectLegOfDefaultCommand(const fs::path& copy, const std::string& init, const std::string& branch, int step) {
  const fs::path root(SPARSENVS_SOURCE_DIR);
  const Checkpoint shipped = LoadCheckpoint(root / copy);
  EXPECT_EQ(ConfigToJson(shipped.config), ConfigToJson(LoadCheckpoint(root / init).config));
  EXPECT_EQ(shipped.meta.at("options").at("init"), init);
  ExpectCopyOfBranch(shipped, branch, step);
}

TEST(CheckpointTest, TheAssemblyWeightsAreTheirBranchOfTheRayPositionWeightsAtTheEndOfItsSchedule) {
  // DEFAULT_COMMAND.sh's third leg: 6000 steps from ray_position.ckpt with 60 assemblies.
  ExpectLegOfDefaultCommand("examples/weights/default/assembly.ckpt", "examples/weights/default/ray_position.ckpt",
                            "assembly", 6000);
}

TEST(CheckpointTest, TheDefaultWeightsAreThePixels400ScheduleBranchOfTheAssemblyWeightsAtTheEndOfItsSchedule) {
  // DEFAULT_COMMAND.sh's last leg: 6000 steps from assembly.ckpt with 200 assemblies at 400x400.
  ExpectLegOfDefaultCommand(kDefaultCheckpoint, "examples/weights/default/assembly.ckpt", "pixels400_schedule", 6000);
}

TEST(GrowTest, TheGrownNetworkComputesWhatTheCheckpointComputesAndItsNewWeightsLearn) {
  NetworkConfig config = fixtures::TinyConfig();  // 1 fusion layer, density and colour MLPs 16 wide
  Network original(config);
  Checkpoint c;
  PutWeights(original, &c);
  c.config = config;
  // TinyConfig's encoder is 8 / 8 / 12 / 16 wide; the decoder's up2 reads [H/8 map (12) | H/4 skip (8)].
  const NetworkConfig to = GrownConfig(config, {40, 24, 3, 12, 16, 20, true, 4}, "a.ckpt");
  EXPECT_TRUE(to.pixel_colours);
  EXPECT_EQ(to.ray_position_frequencies, 4);
  EXPECT_EQ(to.density_hidden, 40);
  EXPECT_EQ(to.color_hidden, 24);
  EXPECT_EQ(to.fusion_layers, 3);
  EXPECT_EQ(to.enc_channels_2, 16);
  EXPECT_EQ(to.enc_channels_4, 16);
  torch::manual_seed(3);
  Network grown = GrowNetwork(c, to, "a.ckpt");
  EXPECT_GT(grown->parameters().size(), original->parameters().size());

  // fp64 forward passes on the same sources and samples: what the grown one adds must be exactly zero.
  const fixtures::TestCameras cams = fixtures::ArcCameras(3, 40, 32, 1.0, torch::kDouble);
  torch::manual_seed(6);
  const torch::Tensor images = torch::rand({3, 3, 32, 40}, torch::kDouble);
  const RayBatch rays = fixtures::TargetRays(24, 1.0, torch::kDouble);
  const torch::Tensor points = fixtures::SamplePoints(rays, 16);
  const torch::Tensor position = std::get<0>(torch::rand({24, 16}, torch::kDouble).sort(1));  // the original reads none
  auto run = [&](Network& network) {
    network->to(torch::kDouble);
    return network->forward(network->Encode(images, cams.intrinsics, cams.rotation, cams.translation), points, rays.directions, position);
  };
  const SampleOutput a = run(original);
  const SampleOutput b = run(grown);
  ASSERT_GT(a.sigma.abs().max().item<double>(), 0);
  EXPECT_LT((a.sigma - b.sigma).abs().max().item<double>(), 1e-12);
  EXPECT_LT((a.rgb - b.rgb).abs().max().item<double>(), 1e-12);

  // Every new weight block gets a gradient, so that training can use it.
  (b.sigma.sum() + b.rgb.sum()).backward();
  auto grad_norm = [&](const std::string& name, int64_t dim, int64_t from) {
    const torch::Tensor g = grown->named_parameters()[name].grad();
    return g.narrow(dim, from, g.size(dim) - from).abs().sum().item<double>();
  };
  EXPECT_GT(grad_norm("fusion_layers.2.attention.out.weight", 0, 0), 0);
  EXPECT_GT(grad_norm("fusion_layers.2.ffn2.weight", 0, 0), 0);
  EXPECT_GT(grad_norm("density_mlp.6.weight", 1, 16), 0);  // the new units' outgoing weights
  EXPECT_GT(grad_norm("color_mlp.3.weight", 1, 16), 0);
  EXPECT_GT(grad_norm("feature_net.head.weight", 1, 8), 0);  // the new H/4 channels' outgoing weights
  EXPECT_GT(grad_norm("feature_net.down3.conv1.weight", 1, 12), 0);
  EXPECT_GT(grad_norm("ray_position.weight", 0, 0), 0);  // the position code's map, zero to start
  // The pixel colours' columns, appended to fusion_in ([f | mean | var] of d = 8 each) and color_in
  // (the same and delta_d, 4).
  EXPECT_EQ(grown->fusion_in->weight.size(1), 3 * 8 + 9);
  EXPECT_GT(grad_norm("fusion_in.weight", 1, 3 * 8), 0);
  EXPECT_GT(grad_norm("color_in.weight", 1, 3 * 8 + 4), 0);
  const torch::Tensor up2 = grown->named_parameters()["feature_net.up2.weight"].grad();
  EXPECT_GT(up2.narrow(1, 12, 8).abs().sum().item<double>(), 0);  // the new H/8 channels, between the two parts
  // The old skip channels moved from columns 12-19 to 20-27, with their weights (8 old outputs).
  const torch::Tensor up2_old = c.tensors.at("model/feature_net.up2.weight");
  EXPECT_TRUE(torch::equal(grown->named_parameters()["feature_net.up2.weight"].narrow(0, 0, 8).narrow(1, 20, 8),
                           up2_old.narrow(1, 12, 8).to(torch::kDouble)));

  // Sizes that cannot grow without changing the function, or that would shrink, are refused.
  EXPECT_THROW(GrownConfig(config, {8, 0, 0}, "a.ckpt"), Error);
  EXPECT_THROW(GrownConfig(config, {0, 0, 0, 0, 0, 8}, "a.ckpt"), Error);
  NetworkConfig wider = to;
  wider.fusion_dim = 32;
  EXPECT_THROW(GrowNetwork(c, wider, "a.ckpt"), Error);
  NetworkConfig wider_h16 = to;  // the feature Transformer's width
  wider_h16.enc_channels_4 = 32;
  EXPECT_THROW(GrowNetwork(c, wider_h16, "a.ckpt"), Error);
  NetworkConfig mha = config;
  mha.fusion = "mha";
  EXPECT_THROW(GrownConfig(mha, {0, 0, 2}, "a.ckpt"), Error);
  EXPECT_THROW(GrownConfig(to, {0, 0, 0, 0, 0, 0, false, 6}, "a.ckpt"), Error);  // a code of another size
  EXPECT_EQ(GrownConfig(to, {0, 0, 0, 0, 0, 0, false, 4}, "a.ckpt").ray_position_frequencies, 4);
}

}  // namespace
}  // namespace sparsenvs
