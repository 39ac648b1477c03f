#include "io/image_io.h"

#include <gtest/gtest.h>

#include <exiv2/exiv2.hpp>
#include <opencv2/imgcodecs.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/exif.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

// Files are written with OpenCV directly (BGR order), not with our own writer.
TEST(ImageIoTest, EightBitBgrBecomesRgbInUnitRange) {
  testing::TempDir dir;
  cv::Mat bgr(2, 3, CV_8UC3, cv::Scalar(0, 0, 255));  // pure red
  bgr.at<cv::Vec3b>(1, 2) = {255, 128, 0};            // B=255, G=128
  cv::imwrite((dir / "a.png").string(), bgr);
  const cv::Mat rgb = LoadImageRgb(dir / "a.png");
  ASSERT_EQ(rgb.type(), CV_32FC3);
  EXPECT_EQ(rgb.at<cv::Vec3f>(0, 0), cv::Vec3f(1, 0, 0));
  EXPECT_FLOAT_EQ(rgb.at<cv::Vec3f>(1, 2)[1], 128.f / 255.f);
  EXPECT_FLOAT_EQ(rgb.at<cv::Vec3f>(1, 2)[2], 1.f);
}

TEST(ImageIoTest, SixteenBitGreyAndAlphaAreHandledAsDocumented) {
  testing::TempDir dir;
  cv::Mat grey16(1, 2, CV_16UC1);
  grey16.at<uint16_t>(0, 0) = 65535;
  grey16.at<uint16_t>(0, 1) = 13107;  // 0.2
  cv::imwrite((dir / "g16.png").string(), grey16);
  const cv::Mat g = LoadImageRgb(dir / "g16.png");
  EXPECT_EQ(g.at<cv::Vec3f>(0, 0), cv::Vec3f(1, 1, 1));
  EXPECT_NEAR(g.at<cv::Vec3f>(0, 1)[2], 0.2f, 1e-6);

  cv::Mat bgra(1, 3, CV_8UC4);
  bgra.at<cv::Vec4b>(0, 0) = {0, 0, 0, 0};      // transparent black -> background
  bgra.at<cv::Vec4b>(0, 1) = {0, 0, 255, 255};  // opaque red
  bgra.at<cv::Vec4b>(0, 2) = {0, 0, 0, 51};     // 20 % black over white -> 0.8
  cv::imwrite((dir / "rgba.png").string(), bgra);
  const cv::Mat white = LoadImageRgb(dir / "rgba.png");
  EXPECT_EQ(white.at<cv::Vec3f>(0, 0), cv::Vec3f(1, 1, 1));
  EXPECT_EQ(white.at<cv::Vec3f>(0, 1), cv::Vec3f(1, 0, 0));
  EXPECT_NEAR(white.at<cv::Vec3f>(0, 2)[0], 0.8f, 1e-6);
  ImageLoadOptions black;
  black.background = {0, 0, 0};
  EXPECT_EQ(LoadImageRgb(dir / "rgba.png", black).at<cv::Vec3f>(0, 0), cv::Vec3f(0, 0, 0));
}

TEST(ImageIoTest, SaveThenLoadQuantisesToEightBits) {
  testing::TempDir dir;
  cv::Mat rgb(4, 4, CV_32FC3, cv::Scalar(0.25f, 0.5f, 1.5f));  // 1.5 saturates
  SaveImageRgb(dir / "s.png", rgb);
  const cv::Mat back = LoadImageRgb(dir / "s.png");
  EXPECT_NEAR(back.at<cv::Vec3f>(2, 2)[0], 64.f / 255.f, 1e-6);  // round(0.25 * 255) = 64
  EXPECT_EQ(back.at<cv::Vec3f>(2, 2)[2], 1.f);
  SaveImageRgb(dir / "s16.png", rgb, 16);
  EXPECT_NEAR(LoadImageRgb(dir / "s16.png").at<cv::Vec3f>(0, 0)[0], 0.25f, 1e-5);
}

TEST(ImageIoTest, ExifOrientationIsApplied) {
  testing::TempDir dir;
  cv::Mat bgr(20, 40, CV_8UC3, cv::Scalar(10, 20, 30));
  const auto path = dir / "rotated.jpg";
  cv::imwrite(path.string(), bgr);
  {
    auto image = Exiv2::ImageFactory::open(path.string());
    image->readMetadata();
    Exiv2::ExifData& exif = image->exifData();
    exif["Exif.Image.Orientation"] = uint16_t(6);  // rotate 90 degrees clockwise to display
    exif["Exif.Photo.FocalLengthIn35mmFilm"] = uint16_t(28);
    exif["Exif.Image.Make"] = "TestMake";
    image->writeMetadata();
  }
  const cv::Mat upright = LoadImageRgb(path);
  EXPECT_EQ(upright.cols, 20);
  EXPECT_EQ(upright.rows, 40);
  const ExifInfo info = ReadExif(path);
  EXPECT_EQ(info.orientation, 6);
  EXPECT_EQ(info.make, "TestMake");
  ASSERT_TRUE(info.focal_length_35mm);
  EXPECT_EQ(*info.focal_length_35mm, 28);
}

TEST(ImageIoTest, FocalFromExifFollowsBothDefinitions) {
  ExifInfo exif;
  exif.focal_length_35mm = 28;
  // 35 mm equivalent over the diagonal: 28 / 43.2666 * hypot(4032, 3024) = 28 / 43.2666 * 5040.
  FocalEstimate e = FocalFromExif(exif, 4032, 3024);
  EXPECT_EQ(e.source, FocalSource::kEquivalent35mm);
  EXPECT_NEAR(e.focal_px, 28 / 43.2666 * 5040, 1e-9);
  // Focal-plane resolution wins when present: 4.25 mm x 1000 px/mm at 4032 px, image 1008 wide.
  exif.focal_length_mm = 4.25;
  exif.focal_plane_px_per_mm_x = 1000;
  exif.pixel_width = 4032;
  e = FocalFromExif(exif, 1008, 756);
  EXPECT_EQ(e.source, FocalSource::kFocalPlane);
  EXPECT_NEAR(e.focal_px, 4.25 * 1000 * 1008 / 4032, 1e-9);
  EXPECT_EQ(FocalFromExif(ExifInfo{}, 100, 100).source, FocalSource::kNone);
}

// A photo whose EXIF says it is over 2^31 pixels wide (found by the exif fuzzer; the cast to int was
// undefined behaviour): the dimension is left out, the rest of the block is read.
TEST(ImageIoTest, ExifPixelDimensionsBeyondAnyCameraAreLeftOut) {
  const std::filesystem::path corpus = std::filesystem::path(SPARSENVS_SOURCE_DIR) / "tests/fuzz/corpus/exif";
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(corpus)) {
    if (entry.path().filename().string().rfind("finding_pixel_dimension", 0) != 0) continue;
    const ExifInfo exif = ReadExif(entry.path());
    EXPECT_TRUE(!exif.pixel_width || (*exif.pixel_width > 0 && *exif.pixel_width <= (1 << 20))) << entry.path();
    EXPECT_TRUE(!exif.pixel_height || (*exif.pixel_height > 0 && *exif.pixel_height <= (1 << 20))) << entry.path();
    ++files;
  }
  EXPECT_GE(files, 1);
}

// A JPEG with bytes that are not a marker before its frame header, which claims 65487 x 11227 pixels
// (found as an out-of-memory by the image_header fuzzer): libjpeg skips such bytes, and so does the
// header check, which refuses the size before anything is decoded.
TEST(ImageIoTest, AHugeFrameAfterJunkIsRefusedBeforeDecoding) {
  const std::filesystem::path file =
      std::filesystem::path(SPARSENVS_SOURCE_DIR) / "tests/fuzz/corpus/image_header/finding_junk_before_frame_header.jpg";
  testing::ExpectError([&] { ReadImageSize(file); }, "header says 65487x11227, above the limit");
  testing::ExpectError([&] { LoadImageRgb(file); }, "header says 65487x11227");
  // The same with FF 00 (a stuffed zero, which libjpeg discards as it does junk) before the frame
  // header: that pair was read as a segment whose length skipped the frame header, and libjpeg then
  // decoded 65338 x 12079 (a later out-of-memory of the same fuzzer).
  const std::filesystem::path stuffed =
      std::filesystem::path(SPARSENVS_SOURCE_DIR) / "tests/fuzz/corpus/image_header/finding_stuffed_zero_before_frame_header.jpg";
  testing::ExpectError([&] { ReadImageSize(stuffed); }, "header says 12079x65338, above the limit");
}

TEST(ImageIoTest, CorruptFilesAreRejectedWithTheirName) {
  testing::TempDir dir;
  cv::Mat bgr(64, 64, CV_8UC3, cv::Scalar(1, 2, 3));
  cv::randu(bgr, 0, 255);
  std::vector<uchar> png, jpg;
  cv::imencode(".png", bgr, png);
  cv::imencode(".jpg", bgr, jpg);
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"empty.png", ""},
      {"text.jpg", "this is not an image\n"},
      {"truncated.png", std::string(png.begin(), png.begin() + png.size() / 3)},
      {"header only.jpg", std::string(jpg.begin(), jpg.begin() + 20)},
      {"truncated.jpg", std::string(jpg.begin(), jpg.begin() + jpg.size() * 2 / 3)},
  };
  for (const auto& [name, bytes] : cases) {
    testing::WriteBytes(dir / name, bytes);
    try {
      LoadImageRgb(dir / name);
      ADD_FAILURE() << "accepted " << name;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(LoadImageRgb(dir / "missing.png"), Error);
  ImageLoadOptions small;
  small.max_pixels = 100;
  testing::WriteBytes(dir / "big.png", std::string(png.begin(), png.end()));
  EXPECT_THROW(LoadImageRgb(dir / "big.png", small), Error);
}

// ImageCheck::kHeader reads a PNG's size from its first 33 bytes; the sizes must be those that
// decoding gives, for every kind of PNG OpenCV writes, and other formats fall back to decoding.
TEST(ImageIoTest, HeaderSizeOfPngsIsTheDecodedSize) {
  testing::TempDir dir;
  const std::vector<std::pair<std::string, cv::Mat>> images = {
      {"rgb8.png", cv::Mat(23, 37, CV_8UC3, cv::Scalar(1, 2, 3))},    {"rgb16.png", cv::Mat(5, 300, CV_16UC3, cv::Scalar(9, 8, 7))},
      {"grey8.png", cv::Mat(41, 2, CV_8UC1, cv::Scalar(4))},          {"grey16.png", cv::Mat(1, 1, CV_16UC1, cv::Scalar(5))},
      {"rgba8.png", cv::Mat(17, 19, CV_8UC4, cv::Scalar(1, 2, 3, 4))}, {"wide.png", cv::Mat(3, 1999, CV_8UC3, cv::Scalar(0))}};
  for (const auto& [name, mat] : images) {
    cv::imwrite((dir / name).string(), mat);
    EXPECT_EQ(ReadImageSize(dir / name, ImageCheck::kHeader), cv::Size(mat.cols, mat.rows)) << name;
    EXPECT_EQ(ReadImageSize(dir / name, ImageCheck::kDecode), cv::Size(mat.cols, mat.rows)) << name;
  }
  // A bilevel (1-bit) PNG.
  cv::imwrite((dir / "bilevel.png").string(), cv::Mat(13, 29, CV_8UC1, cv::Scalar(255)), {cv::IMWRITE_PNG_BILEVEL, 1});
  EXPECT_EQ(ReadImageSize(dir / "bilevel.png", ImageCheck::kHeader), cv::Size(29, 13));
  // A JPEG shown rotated by its EXIF orientation is decoded, so its sides come out swapped.
  const auto rotated = dir / "rotated.jpg";
  cv::imwrite(rotated.string(), cv::Mat(20, 40, CV_8UC3, cv::Scalar(10, 20, 30)));
  {
    auto image = Exiv2::ImageFactory::open(rotated.string());
    image->readMetadata();
    image->exifData()["Exif.Image.Orientation"] = uint16_t(6);
    image->writeMetadata();
  }
  EXPECT_EQ(ReadImageSize(rotated, ImageCheck::kHeader), cv::Size(20, 40));
}

TEST(ImageIoTest, HeaderCheckRefusesBadPngHeadersWithTheFileName) {
  testing::TempDir dir;
  std::vector<uchar> encoded;
  cv::imencode(".png", cv::Mat(48, 64, CV_8UC3, cv::Scalar(1, 2, 3)), encoded);
  const std::string png(encoded.begin(), encoded.end());
  // The IHDR fields at their offsets: width 16-19, height 20-23, depth 24, colour type 25, CRC 29-32.
  auto with = [&](size_t offset, const std::string& bytes) { return png.substr(0, offset) + bytes + png.substr(offset + bytes.size()); };
  // Headers with a correct checksum but impossible or huge contents get it from the test's own
  // table-driven CRC-32 (PNG specification, annex D).
  auto crc32 = [](const std::string& data) {
    uint32_t table[256];
    for (uint32_t n = 0; n < 256; ++n) {
      uint32_t c = n;
      for (int k = 0; k < 8; ++k) c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      table[n] = c;
    }
    uint32_t c = 0xFFFFFFFFu;
    for (unsigned char b : data) c = table[(c ^ b) & 0xFF] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
  };
  auto be32 = [](uint32_t v) { return std::string{static_cast<char>(v >> 24), static_cast<char>(v >> 16), static_cast<char>(v >> 8), static_cast<char>(v)}; };
  auto ihdr = [&](uint32_t width, uint32_t height, char depth, char colour) {
    const std::string chunk = "IHDR" + be32(width) + be32(height) + std::string{depth, colour, 0, 0, 0};
    return png.substr(0, 12) + chunk + be32(crc32(chunk)) + png.substr(33);
  };
  testing::WriteBytes(dir / "same.png", ihdr(64, 48, 8, 2));
  EXPECT_EQ(ReadImageSize(dir / "same.png", ImageCheck::kHeader), cv::Size(64, 48));  // the test's CRC agrees
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"empty.png", ""},
      {"signature only.png", png.substr(0, 8)},
      {"cut in the header.png", png.substr(0, 32)},
      {"flipped width bit.png", with(18, std::string(1, static_cast<char>(png[18] ^ 0x10)))},
      {"wrong chunk.png", with(12, "IDAT")},
      {"zero width.png", ihdr(0, 48, 8, 2)},
      {"depth 3.png", ihdr(64, 48, 3, 2)},
      {"colour type 5.png", ihdr(64, 48, 8, 5)},
      {"huge.png", ihdr(200000, 200000, 8, 2)},
  };
  for (const auto& [name, bytes] : cases) {
    testing::WriteBytes(dir / name, bytes);
    try {
      ReadImageSize(dir / name, ImageCheck::kHeader);
      ADD_FAILURE() << "accepted " << name;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  }
  // Damage after the header: the header check passes, decoding refuses (the documented contract).
  testing::WriteBytes(dir / "cut later.png", png.substr(0, png.size() / 2));
  EXPECT_EQ(ReadImageSize(dir / "cut later.png", ImageCheck::kHeader), cv::Size(64, 48));
  EXPECT_THROW(ReadImageSize(dir / "cut later.png", ImageCheck::kDecode), Error);
}

}  // namespace
}  // namespace sparsenvs
