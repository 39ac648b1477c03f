// Depth files and point clouds against bytes written out from the formats' definitions, and back.
#include "io/depth_io.h"

#include <gtest/gtest.h>

#include <cstring>
#include <opencv2/imgcodecs.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

cv::Mat Ramp(int width, int height) {
  cv::Mat d(height, width, CV_32F);
  for (int r = 0; r < height; ++r)
    for (int c = 0; c < width; ++c) d.at<float>(r, c) = 1.25f + 0.5f * r + 0.03125f * c + 1e-7f * (r * width + c);
  return d;
}

// PFM stores the bottom row first: a 2x2 map written by hand, little-endian floats.
TEST(DepthIoTest, PfmHasTheFormatsBytesAndReadsBack) {
  testing::TempDir dir;
  cv::Mat d = (cv::Mat_<float>(2, 2) << 1.0f, 2.0f, 3.0f, 4.5f);
  WriteDepthPfm(dir / "d.pfm", d);
  std::string expected = "Pf\n2 2\n-1\n";
  for (float v : {3.0f, 4.5f, 1.0f, 2.0f}) expected.append(reinterpret_cast<const char*>(&v), 4);
  EXPECT_EQ(ReadFile(dir / "d.pfm"), expected);
  const cv::Mat ramp = Ramp(7, 5);
  WriteDepthPfm(dir / "ramp.pfm", ramp);
  EXPECT_EQ(cv::norm(ReadDepthFile(dir / "ramp.pfm"), ramp, cv::NORM_INF), 0);
}

TEST(DepthIoTest, NpyAndPng16ReadBackToTheirPrecision) {
  testing::TempDir dir;
  const cv::Mat ramp = Ramp(9, 6);
  WriteDepthNpy(dir / "d.npy", ramp);
  EXPECT_EQ(cv::norm(ReadDepthFile(dir / "d.npy"), ramp, cv::NORM_INF), 0) << "float32 exactly";
  const double unit = 4.0 / 65535;
  WriteDepthPng16(dir / "d.png", ramp, unit);
  const cv::Mat counts = cv::imread((dir / "d.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(counts.type(), CV_16U);
  EXPECT_EQ(counts.at<uint16_t>(2, 3), static_cast<uint16_t>(std::lround(ramp.at<float>(2, 3) / unit)));
  EXPECT_LE(cv::norm(ReadDepthFile(dir / "d.png", unit), ramp, cv::NORM_INF), 0.5 * unit + 1e-6);
  testing::WriteBytes(dir / "bad.pfm", "Pf\n2 2\n-1\nshort");
  testing::ExpectError([&] { ReadDepthFile(dir / "bad.pfm"); }, "bad.pfm");
  testing::ExpectError([&] { ReadDepthFile(dir / "d.exr"); }, "unknown depth file type");
}

TEST(DepthIoTest, PlyHasTheFormatsHeaderAndReadsBack) {
  testing::TempDir dir;
  PointCloud cloud;
  cloud.points = {{1.5f, -2.0f, 3.25f}, {0.0f, 0.125f, -7.0f}};
  cloud.colours = {{255, 0, 10}, {1, 2, 3}};
  WritePly(dir / "c.ply", cloud);
  const std::string bytes = ReadFile(dir / "c.ply");
  const std::string header =
      "ply\nformat binary_little_endian 1.0\ncomment written by sparsenvs\nelement vertex 2\nproperty float x\nproperty float y\n"
      "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  ASSERT_EQ(bytes.substr(0, header.size()), header);
  ASSERT_EQ(bytes.size(), header.size() + 2 * 15);
  float x = 0;
  std::memcpy(&x, &bytes[header.size() + 15 + 8], 4);
  EXPECT_EQ(x, -7.0f);
  EXPECT_EQ(static_cast<uint8_t>(bytes[header.size() + 12]), 255);
  const PointCloud back = ReadPly(dir / "c.ply");
  ASSERT_EQ(back.points.size(), 2u);
  EXPECT_EQ(back.points[1], cloud.points[1]);
  EXPECT_EQ(back.colours[0], cloud.colours[0]);
  // The ASCII form of the same cloud reads the same.
  testing::WriteBytes(dir / "a.ply", "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
                                     "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
                                     "1.5 -2 3.25 255 0 10\n0 0.125 -7 1 2 3\n");
  const PointCloud ascii = ReadPly(dir / "a.ply");
  EXPECT_EQ(ascii.points, cloud.points);
  EXPECT_EQ(ascii.colours, cloud.colours);
  testing::WriteBytes(dir / "short.ply", header + "abc");
  testing::ExpectError([&] { ReadPly(dir / "short.ply"); }, "ends before");
}

}  // namespace
}  // namespace sparsenvs
