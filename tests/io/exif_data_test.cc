// EXIF of fern's raw phone photos against the focal COLMAP solved for them (poses_bounds.npy).
#include <gtest/gtest.h>

#include "io/exif.h"
#include "io/llff.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

TEST(FernExifTest, FocalFromExifMatchesTheSolvedFocal) {
  SPARSENVS_REQUIRE_DATA("llff/fern/raw/IMG_4026.JPG");
  const auto rows = ReadPosesBounds(testing::DataDir() / "llff/fern/poses_bounds.npy");
  const double solved_focal = rows[0].block(2, 4);  // at 4032 x 3024
  const ExifInfo exif = ReadExif(testing::DataDir() / "llff/fern/raw/IMG_4026.JPG");
  EXPECT_EQ(exif.make, "Apple");
  EXPECT_EQ(exif.orientation, 1);
  ASSERT_TRUE(exif.focal_length_mm);
  EXPECT_NEAR(*exif.focal_length_mm, 4.0, 0.01);
  const FocalEstimate focal = FocalFromExif(exif, 4032, 3024);
  ASSERT_NE(focal.source, FocalSource::kNone) << focal.explanation;
  EXPECT_NEAR(focal.focal_px / solved_focal, 1.0, 0.01) << focal.explanation;
}

}  // namespace
}  // namespace sparsenvs
