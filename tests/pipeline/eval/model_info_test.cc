// model-info: with no --checkpoint it describes the default weights every other command uses, not
// the built-in configuration; its parameter counts are the network's.
#include "pipeline/eval/model_info.h"

#include <gtest/gtest.h>

#include <string>

#include "io/check.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/weights.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

// The number printed after `label` on its line of the description.
double Figure(const std::string& text, const std::string& label) {
  const size_t at = text.find("  " + label + " ");
  if (at == std::string::npos) return -1;
  return std::stod(text.substr(at + label.size() + 2));
}

TEST(ModelInfoTest, WithoutACheckpointItDescribesTheDefaultWeights) {
  const std::string info = ModelInfo(ModelInfoOptions{});
  EXPECT_EQ(info.rfind("checkpoint " + LocateWeights(kDefaultCheckpoint) + " (step 6000 of a run trained on from assembly.ckpt, whose own runs the file does not record)\n", 0), 0u) << info.substr(0, 200);
  // The default weights render with 32 + 32 samples and read a 6-frequency position code on the
  // ray (docs/training.md); the built-in configuration has 48 + 48 samples and no code.
  EXPECT_NE(info.find("3 views, 504x378 sources, 32 coarse + 32 fine samples"), std::string::npos);
  EXPECT_NE(info.find("\"ray_position_frequencies\":6"), std::string::npos);
  const Checkpoint weights = LoadCheckpoint(LocateWeights(kDefaultCheckpoint));
  EXPECT_NE(info.find("config " + ConfigToJson(weights.config).dump() + "\n"), std::string::npos);
  // Its parameters: every "model/" tensor of the file but the buffers, counted from the file.
  double in_file = 0;
  for (const auto& [name, tensor] : weights.tensors)
    if (name.rfind("model/", 0) == 0) in_file += tensor.numel();
  const double total = Figure(info, "total");
  EXPECT_GT(total, 0.9 * in_file);
  EXPECT_LE(total, in_file);
  EXPECT_GT(Figure(info, "total per ray"), 0);

  ModelInfoOptions built_in;
  built_in.built_in = true;
  const std::string plain = ModelInfo(built_in);
  EXPECT_EQ(plain.rfind("built-in configuration, random weights\n", 0), 0u);
  EXPECT_NE(plain.find("48 coarse + 48 fine samples"), std::string::npos);
  EXPECT_EQ(Figure(plain, "total"), 299650);  // the built-in network's size, as earlier sessions measured it (docs/design.md §4)

  ModelInfoOptions missing;
  missing.checkpoint = "/nonexistent.ckpt";
  testing::ExpectError([&] { ModelInfo(missing); }, "/nonexistent.ckpt");
  ModelInfoOptions no_views;
  no_views.views = 0;
  EXPECT_THROW(no_views.Check(), Error);
}

}  // namespace
}  // namespace sparsenvs
