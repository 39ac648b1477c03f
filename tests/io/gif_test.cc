// The GIF writer: the LZW stream against a published worked example, the whole file against an
// independent decoder (ffmpeg's), and the palette/dither against what they promise.
#include "io/gif.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "io/atomic_file.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

// The 10 x 10, 4-colour sample image of Matthew Flickinger's "What's In A GIF" walk-through of the
// GIF89a format, with the LZW bytes printed there (minimum code size 2, one 22-byte sub-block).
TEST(GifTest, LzwMatchesThePublishedWorkedExample) {
  const std::vector<std::string> rows = {"1111122222", "1111122222", "1111122222", "1110000222", "1110000222",
                                         "2220000111", "2220000111", "2222211111", "2222211111", "2222211111"};
  std::vector<uint8_t> indices;
  for (const std::string& row : rows)
    for (char c : row) indices.push_back(static_cast<uint8_t>(c - '0'));
  const std::string expected = "\x8c\x2d\x99\x87\x2a\x1c\xdc\x33\xa0\x02\x75\xec\x95\xfa\xa8\xde\x60\x8c\x04\x91\x4c\x01";
  EXPECT_EQ(GifLzw(indices, 2), expected);
}

TEST(GifTest, FlatColoursOnThePaletteStayExactAndOthersDitherToTheirMean) {
  const auto palette = GifPalette();
  cv::Mat exact(8, 8, CV_32FC3, cv::Scalar(palette[100][0] / 255.0, palette[100][1] / 255.0, palette[100][2] / 255.0));
  const cv::Mat q = QuantizeForGif(exact);
  for (int i = 0; i < 64; ++i) EXPECT_EQ(q.at<uint8_t>(i / 8, i % 8), 100);
  // A grey between palette levels: each 4 x 4 tile averages to it within 1/16 of a level step.
  const float grey = 0.37f;
  const cv::Mat between = QuantizeForGif(cv::Mat(8, 8, CV_32FC3, cv::Scalar(grey, grey, grey)));
  for (int c = 0; c < 3; ++c) {
    const int levels = c == 1 ? 7 : 6;
    double mean = 0;
    for (int i = 0; i < 16; ++i) mean += palette[between.at<uint8_t>(i / 4, i % 4)][c] / 255.0 / 16;
    EXPECT_NEAR(mean, grey, 1.0 / (levels - 1) / 16 + 1e-3) << "channel " << c;
  }
}

// ffmpeg decodes what we wrote back to exactly the palette colours of the quantised frames; the
// noise frame fills the 4096-entry code table many times over, so the clear-and-restart path runs.
TEST(GifTest, AnIndependentDecoderReadsBackEveryFrameExactly) {
  if (!testing::HaveProgram("ffmpeg")) GTEST_SKIP() << "ffmpeg not installed (scripts/setup.sh installs it)";
  testing::TempDir dir;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::vector<cv::Mat> frames;
  cv::Mat noise(120, 161, CV_32FC3), ramp(120, 161, CV_32FC3);
  for (int y = 0; y < noise.rows; ++y)
    for (int x = 0; x < noise.cols; ++x) {
      noise.at<cv::Vec3f>(y, x) = {u(rng), u(rng), u(rng)};
      ramp.at<cv::Vec3f>(y, x) = {x / 160.f, y / 119.f, 0.5f};
    }
  frames = {noise, ramp, noise};
  WriteAnimatedGif(dir / "a.gif", frames, 7);
  const std::string raw = (dir / "a.rgb").string();
  const testing::CliResult r = testing::RunShell("ffmpeg -loglevel error -i '" + (dir / "a.gif").string() +
                                                 "' -vsync passthrough -f rawvideo -pix_fmt rgb24 '" + raw + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string bytes = ReadFile(raw);
  const size_t frame_bytes = 120 * 161 * 3;
  ASSERT_EQ(bytes.size(), frames.size() * frame_bytes);
  const auto palette = GifPalette();
  for (size_t f = 0; f < frames.size(); ++f) {
    const cv::Mat q = QuantizeForGif(frames[f]);
    int wrong = 0;
    for (int i = 0; i < q.rows * q.cols; ++i)
      for (int c = 0; c < 3; ++c)
        wrong += static_cast<uint8_t>(bytes[f * frame_bytes + i * 3 + c]) != palette[q.at<uint8_t>(i / q.cols, i % q.cols)][c];
    EXPECT_EQ(wrong, 0) << "frame " << f;
  }
}

}  // namespace
}  // namespace sparsenvs
