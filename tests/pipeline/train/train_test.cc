// The trainer: a resumed run is the same run, each training option changes the run as it says
// and resumes exactly, and evaluation scenes are refused.
#include "pipeline/train/train.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <set>

#include "io/atomic_file.h"
#include "io/check.h"
#include "pipeline/datagen/synth.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/training_data.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"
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

// --surface-samples: the steps train the surface pass (samples inside each ray's own interval), the
// run differs from a coarse-to-fine one, records its options and resumes exactly.
TEST(TrainTest, SurfacePassStepsLearnRecordTheirOptionsAndResumeExactly) {
  testing::TempDir dir;
  TrainOptions o = TinyRunOnTwoScenes(dir.path(), 6);
  o.surface_samples = 4;
  o.surface_context = 3;
  o.surface_margin = 0.2;
  const Checkpoint a = TrainStraightAndResumed(o, dir.path());
  EXPECT_EQ(a.meta["options"]["surface_samples"], 4);
  EXPECT_EQ(a.meta["options"]["surface_context"], 3);
  EXPECT_DOUBLE_EQ(a.meta["options"]["surface_margin"].get<double>(), 0.2);
  TrainOptions plain = o;
  plain.surface_samples = plain.surface_context = 0;
  plain.out = (dir / "plain").string();
  Train(plain);
  const Checkpoint b = LoadCheckpoint(dir / "plain/latest.ckpt");
  EXPECT_FALSE(b.meta["options"].contains("surface_samples"));
  EXPECT_FALSE(torch::equal(a.tensors.at("model/density_mlp.6.weight"), b.tensors.at("model/density_mlp.6.weight")));
  EXPECT_FALSE(a.meta["options"].contains("surface_joint"));
  // Both passes in each step: resumes exactly too, and learns other weights than either pass alone.
  TrainOptions joint = o;
  joint.surface_joint = true;
  joint.out = (dir / "joint").string();
  const Checkpoint c = TrainStraightAndResumed(joint, dir.path() / "joint_runs");
  EXPECT_EQ(c.meta["options"]["surface_joint"], true);
  for (const Checkpoint* other : {&a, &b})
    EXPECT_FALSE(torch::equal(c.tensors.at("model/density_mlp.6.weight"), other->tensors.at("model/density_mlp.6.weight")));
  o.surface_samples = 0;
  testing::ExpectError([&] { o.Check(); }, "--surface-context needs --surface-samples");
  o.surface_context = 0;
  o.surface_joint = true;
  testing::ExpectError([&] { o.Check(); }, "--surface-joint needs --surface-samples");
  o.surface_samples = 4;
  o.surface_margin = -1;
  testing::ExpectError([&] { o.Check(); }, "--surface-margin must be >= 0");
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
  const Checkpoint b = LoadCheckpoint(dir / "branch/latest.ckpt");
  EXPECT_TRUE(b.config.composite_background);
  // Its file records the run its weights came from, and a run from it records both, so that the
  // provenance counts every step.
  ASSERT_EQ(b.meta["legs"].size(), 1u);
  EXPECT_EQ(b.meta["legs"][0]["steps"], plain.steps);
  TrainOptions twig = branch;
  twig.out = (dir / "twig").string();
  twig.init_checkpoint = (dir / "branch/latest.ckpt").string();
  twig.steps = 1;
  Train(twig);
  EXPECT_EQ(WeightsProvenance(LoadCheckpoint(dir / "twig/latest.ckpt")),
            "step 1; " + std::to_string(plain.steps + 3) + " steps over 3 training runs");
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

}  // namespace
}  // namespace sparsenvs
