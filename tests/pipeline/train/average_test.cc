// `average`: the weighted mean of one network's checkpoints, in fp64, and the files it refuses.
#include "pipeline/train/average.h"

#include <gtest/gtest.h>

#include "io/check.h"
#include "pipeline/render/checkpoint.h"
#include "tests/model/network_fixtures.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

TEST(AverageTest, AveragedWeightsAreTheWeightedMeanOfOneNetworksCheckpoints) {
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

TEST(AverageTest, AveragingFilesWritesTheMeanOfWhatTheyHold) {
  testing::TempDir dir;
  const NetworkConfig config = fixtures::TinyConfig();
  std::vector<std::string> files;
  std::vector<Checkpoint> written;
  for (int seed : {1, 2}) {
    torch::manual_seed(seed);
    Network network(config);
    Checkpoint c;
    PutWeights(network, &c);
    c.config = config;
    c.meta = {{"step", 10 * seed}};
    files.push_back((dir / ("c" + std::to_string(seed) + ".ckpt")).string());
    SaveCheckpoint(c, files.back());
    written.push_back(c);
  }
  AverageOptions o;
  o.checkpoints = files;
  o.weights = {1, 3};
  o.out = (dir / "mean.ckpt").string();
  o.Check();
  AverageFiles(o);
  const Checkpoint mean = LoadCheckpoint(o.out);
  const torch::Tensor a = written[0].tensors.at("model/density_mlp.0.weight"), b = written[1].tensors.at("model/density_mlp.0.weight");
  const torch::Tensor expected = ((a.to(torch::kDouble) + 3.0 * b.to(torch::kDouble)) / 4.0).to(torch::kFloat);
  EXPECT_TRUE(torch::equal(mean.tensors.at("model/density_mlp.0.weight"), expected));
  EXPECT_EQ(mean.meta["averaged_from"][1]["file"], files[1]);
  AverageOptions one = o;
  one.checkpoints = {files[0]};
  EXPECT_THROW(one.Check(), Error);
  AverageOptions mismatched = o;
  mismatched.weights = {1};
  EXPECT_THROW(mismatched.Check(), Error);
}

}  // namespace
}  // namespace sparsenvs
