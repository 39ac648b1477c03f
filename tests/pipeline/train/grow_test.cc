// `grow`: the grown network computes what the checkpoint computes (fp64), and its new weights learn.
#include "pipeline/train/grow.h"

#include <gtest/gtest.h>

#include "io/check.h"
#include "pipeline/render/checkpoint.h"
#include "tests/model/network_fixtures.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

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

TEST(GrowTest, AGrownFileHoldsWeightsOnlyAndRecordsItsOrigin) {
  testing::TempDir dir;
  NetworkConfig config = fixtures::TinyConfig();
  Network original(config);
  Checkpoint c;
  PutWeights(original, &c);
  c.config = config;
  c.meta = {{"step", 120}};
  c.tensors["adam/density_mlp.0.weight/exp_avg"] = torch::ones({2});
  SaveCheckpoint(c, dir / "a.ckpt");
  GrowOptions o;
  o.checkpoint = (dir / "a.ckpt").string();
  o.out = (dir / "g.ckpt").string();
  o.growth.density_hidden = 24;
  o.Check();
  const Checkpoint written = GrowFile(o);
  const Checkpoint read = LoadCheckpoint(dir / "g.ckpt");
  EXPECT_EQ(read.config.density_hidden, 24);
  EXPECT_EQ(read.meta["grown_from"], o.checkpoint);
  EXPECT_EQ(read.meta["grown_from_step"], 120);
  EXPECT_FALSE(HasAdamState(read));
  // The same input grows the same file: the new units' fresh weights are seeded.
  const Checkpoint again = GrowCheckpoint(c, o.growth, o.checkpoint);
  ASSERT_EQ(again.tensors.size(), read.tensors.size());
  for (const auto& [name, tensor] : read.tensors) EXPECT_TRUE(torch::equal(tensor, again.tensors.at(name))) << name;
  o.growth.fusion_layers = -1;
  EXPECT_THROW(o.Check(), Error);
}

}  // namespace
}  // namespace sparsenvs
