#include "pipeline/common/photos.h"

#include <gtest/gtest.h>

#include <exiv2/exiv2.hpp>
#include <opencv2/imgcodecs.hpp>

#include "io/check.h"
#include "io/exif.h"
#include "io/image_io.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

void WritePhoto(const fs::path& path, int width, int height, int orientation) {
  cv::Mat bgr(height, width, CV_8UC3);
  cv::randu(bgr, 0, 255);
  cv::imwrite(path.string(), bgr);
  auto image = Exiv2::ImageFactory::open(path.string());
  image->readMetadata();
  Exiv2::ExifData& exif = image->exifData();
  exif["Exif.Image.Orientation"] = uint16_t(orientation);
  exif["Exif.Photo.FocalLength"] = Exiv2::Rational(17, 4);  // 4.25 mm
  exif["Exif.Photo.FocalPlaneXResolution"] = Exiv2::Rational(2000, 1);
  exif["Exif.Photo.FocalPlaneYResolution"] = Exiv2::Rational(1000, 1);
  exif["Exif.Photo.FocalPlaneResolutionUnit"] = uint16_t(4);  // px per mm
  exif["Exif.Photo.PixelXDimension"] = uint32_t(width);
  exif["Exif.Photo.PixelYDimension"] = uint32_t(height);
  image->writeMetadata();
}

TEST(DownscaleTest, KeepsTheFocalPriorAtTheNewSize) {
  testing::TempDir dir;
  fs::create_directories(dir / "in");
  WritePhoto(dir / "in/a.jpg", 400, 200, 1);
  WritePhoto(dir / "in/b rotated.jpg", 400, 200, 6);  // displayed as 200 x 400
  DownscaleOptions options;
  options.images = (dir / "in").string();
  options.out = (dir / "out").string();
  options.max_size = 100;
  ASSERT_EQ(DownscalePhotos(options).size(), 2u);

  const cv::Mat a = LoadImageRgb(dir / "out/a.jpg");
  EXPECT_EQ(a.cols, 100);
  EXPECT_EQ(a.rows, 50);
  // Before: 4.25 mm x 2 px/um... = 4.25 x 2000 px/mm = 8500 px at 400 wide; after: a quarter.
  const ExifInfo before = ReadExif(dir / "in/a.jpg");
  const ExifInfo after = ReadExif(dir / "out/a.jpg");
  EXPECT_NEAR(FocalFromExif(before, 400, 200).focal_px, 8500, 1e-6);
  EXPECT_NEAR(FocalFromExif(after, 100, 50).focal_px, 8500.0 / 4, 1e-3);

  // The rotated photo is written upright (orientation 1), its x axis was the stored y axis whose
  // density is 1000 px/mm: focal 4.25 x 1000 x (50 / 200).
  const cv::Mat b = LoadImageRgb(dir / "out/b rotated.jpg");
  EXPECT_EQ(b.cols, 50);
  EXPECT_EQ(b.rows, 100);
  const ExifInfo rotated = ReadExif(dir / "out/b rotated.jpg");
  EXPECT_EQ(rotated.orientation, 1);
  EXPECT_NEAR(FocalFromExif(rotated, 50, 100).focal_px, 4.25 * 1000 * 50 / 200, 1e-3);
  for (const auto& entry : fs::directory_iterator(dir / "out"))
    EXPECT_EQ(entry.path().filename().string().find(".partial"), std::string::npos);
}

// 40x30, green 5 * row and red 5 * column: every pixel tells where it came from.
cv::Mat ColourRamp() {
  cv::Mat ramp(30, 40, CV_8UC3);
  for (int y = 0; y < ramp.rows; ++y)
    for (int x = 0; x < ramp.cols; ++x) ramp.at<cv::Vec3b>(y, x) = cv::Vec3b(0, static_cast<uchar>(5 * y), static_cast<uchar>(5 * x));
  return ramp;
}

// A crop keeps the centre: a pixel's colour names its column and row, so the cropped photo's
// corner tells where it was cut. A crop larger than a photo is refused before anything is written.
TEST(DownscaleTest, CropsAtTheCentreBeforeDownscaling) {
  testing::TempDir dir;
  fs::create_directories(dir / "in");
  const cv::Mat ramp = ColourRamp();
  cv::imwrite((dir / "in/ramp.png").string(), ramp);
  DownscaleOptions options;
  options.images = (dir / "in").string();
  options.out = (dir / "out").string();
  options.crop_width = 36, options.crop_height = 24;
  ASSERT_EQ(DownscalePhotos(options).size(), 1u);
  const cv::Mat cropped = cv::imread((dir / "out/ramp.png").string());
  ASSERT_EQ(cropped.size(), cv::Size(36, 24));
  EXPECT_EQ(cropped.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 15, 10)) << "cut 2 columns and 3 rows from the first sides";
  EXPECT_EQ(cropped.at<cv::Vec3b>(23, 35), cv::Vec3b(0, 5 * 26, 5 * 37));

  options.out = (dir / "out2").string();
  options.crop_width = 41;
  testing::ExpectError([&] { DownscalePhotos(options); }, "ramp.png: is 40x30, smaller than the crop 41x24");
  EXPECT_FALSE(fs::exists(dir / "out2"));
  options.crop_height = 0;
  testing::ExpectError([&] { options.Check(); }, "a crop needs both sides positive");
}

// A photo named in quarter_turn is turned clockwise before the crop: its first column, read top
// to bottom, becomes the first row read right to left, so the bottom-left pixel comes first.
TEST(DownscaleTest, TurnsTheNamedPhotosClockwiseBeforeTheCrop) {
  testing::TempDir dir;
  fs::create_directories(dir / "in");
  const cv::Mat ramp = ColourRamp();
  cv::imwrite((dir / "in/turned.png").string(), ramp);
  cv::imwrite((dir / "in/kept.png").string(), ramp.t());  // 30 wide, 40 high
  DownscaleOptions options;
  options.images = (dir / "in").string();
  options.out = (dir / "out").string();
  options.quarter_turn = {"turned.png"};
  options.crop_width = 30, options.crop_height = 38;
  ASSERT_EQ(DownscalePhotos(options).size(), 2u);
  const cv::Mat turned = cv::imread((dir / "out/turned.png").string()), kept = cv::imread((dir / "out/kept.png").string());
  ASSERT_EQ(turned.size(), cv::Size(30, 38));
  ASSERT_EQ(kept.size(), cv::Size(30, 38));
  // Turned: output (x, y) shows input (y + 1, 29 - x) (one row of the 40 cut at each end).
  EXPECT_EQ(turned.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 5 * 29, 5 * 1));
  EXPECT_EQ(turned.at<cv::Vec3b>(0, 29), cv::Vec3b(0, 0, 5 * 1));
  EXPECT_EQ(turned.at<cv::Vec3b>(37, 0), cv::Vec3b(0, 5 * 29, 5 * 38));
  EXPECT_EQ(kept.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 5 * 1)) << "the photo not named is only cropped";
}

TEST(DownscaleTest, RefusesEmptyFoldersAndOverwritingTheOriginals) {
  testing::TempDir dir;
  fs::create_directories(dir / "empty");
  testing::WriteBytes(dir / "empty/notes.txt", "x");
  DownscaleOptions options;
  options.images = (dir / "empty").string();
  options.out = (dir / "out").string();
  EXPECT_THROW(DownscalePhotos(options), Error);
  options.out = options.images;
  EXPECT_THROW(options.Check(), Error);
  // A corrupt photo stops the run before anything is written.
  fs::create_directories(dir / "mixed");
  WritePhoto(dir / "mixed/a.jpg", 64, 64, 1);
  testing::WriteBytes(dir / "mixed/b.jpg", "not a jpeg");
  options.images = (dir / "mixed").string();
  options.out = (dir / "out2").string();
  EXPECT_THROW(DownscalePhotos(options), Error);
  EXPECT_FALSE(fs::exists(dir / "out2"));
}

}  // namespace
}  // namespace sparsenvs
