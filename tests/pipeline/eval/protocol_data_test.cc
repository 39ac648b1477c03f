// The sparse-input protocol's sources on the evaluation scenes, against the published choice
// (RegNeRF's rule on LLFF, DietNeRF's frames on Blender) worked out by hand from the folders' files.
#include <gtest/gtest.h>

#include "io/check.h"
#include "pipeline/eval/protocol.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

std::vector<std::string> Names(const ProtocolScene& p, const std::vector<int>& views) {
  std::vector<std::string> names;
  for (int i : views) names.push_back(p.data.views[i].name);
  return names;
}

// fern has 20 images: the test views are 0, 8 and 16, the 17 others 1-7, 9-15 and 17-19, and
// round(linspace(0, 16, 3)) = 0, 8, 16 picks images 1, 10 and 19 (2: images 1 and 19).
TEST(ProtocolDataTest, FernsSparseSourcesAreImagesOneTenAndNineteen) {
  SPARSENVS_REQUIRE_DATA("llff/fern/images_8");
  const ProtocolScene p = LoadProtocolScene((testing::DataDir() / "llff/fern").string(), "llff");
  ASSERT_EQ(p.data.views.size(), 20u);
  EXPECT_EQ(Names(p, p.FixedSources(3)), (std::vector<std::string>{"image001.png", "image010.png", "image019.png"}));
  EXPECT_EQ(Names(p, p.FixedSources(2)), (std::vector<std::string>{"image001.png", "image019.png"}));
}

// lego's transforms_train.json lists r_0 .. r_99 in order: DietNeRF's frames 26, 86 and 2.
TEST(ProtocolDataTest, LegosSparseSourcesAreDietNerfsFrames) {
  SPARSENVS_REQUIRE_DATA("blender/lego/transforms_train.json");
  const ProtocolScene p = LoadProtocolScene((testing::DataDir() / "blender/lego").string(), "blender");
  EXPECT_EQ(Names(p, p.FixedSources(3)), (std::vector<std::string>{"train_r_26.png", "train_r_86.png", "train_r_2.png"}));
  EXPECT_EQ(p.test.size(), 25u);
}

}  // namespace
}  // namespace sparsenvs
