// A video's frames as photos: the sharpest in each span of time, from a video made here with a
// known blur, and the same frames again for the same video.
#include "pipeline/sfm/video_frames.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/workspace.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

// 24 frames of a texture sliding 2 px a frame, at 8 frames a second; in the middle third every frame
// but the 14th (index 13) blurred, as by motion. Lossless (PNG in Matroska), so blur is all that
// tells the frames apart.
fs::path MakeVideo(const fs::path& dir) {
  cv::Mat texture(120, 240, CV_8UC3);
  cv::randu(texture, 0, 255);
  cv::GaussianBlur(texture, texture, cv::Size(0, 0), 1.0);
  fs::create_directories(dir / "frames");
  for (int i = 0; i < 24; ++i) {
    cv::Mat frame = texture(cv::Rect(2 * i, 0, 160, 120)).clone();
    if (i >= 8 && i < 16 && i != 13) cv::GaussianBlur(frame, frame, cv::Size(0, 0), 3.0);
    char name[32];
    std::snprintf(name, sizeof name, "%02d.png", i);
    cv::imwrite((dir / "frames" / name).string(), frame);
  }
  const fs::path video = dir / "walk.mkv";
  const std::string command = "ffmpeg -v error -y -framerate 8 -i " + testing::Quote((dir / "frames/%02d.png").string()) +
                              " -c:v png " + testing::Quote(video.string());
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
  return video;
}

TEST(VideoFramesTest, TheSharpestFrameOfEachSpanIsKept) {
  if (!testing::HaveProgram("ffmpeg")) {
    if (std::getenv("SPARSENVS_REQUIRE_DATA")) FAIL() << "ffmpeg is not installed (bash scripts/setup.sh)";
    GTEST_SKIP() << "ffmpeg is not installed; run bash scripts/setup.sh";
  }
  testing::TempDir dir;
  const fs::path video = MakeVideo(dir.path());
  VideoFrameOptions o;
  o.video = video.string();
  o.out = (dir / "chosen").string();
  o.candidates = 24;  // every frame
  const std::vector<ChosenFrame> chosen = ChooseVideoFrames(o);
  ASSERT_EQ(chosen.size(), 3u);
  // The middle span's only sharp frame, at 13.5 / 8 s (frame centres); the others in their spans.
  EXPECT_NEAR(chosen[1].seconds, 13.5 / 8, 1e-9);
  EXPECT_LT(chosen[0].seconds, 1.0);
  EXPECT_GT(chosen[2].seconds, 2.0);
  for (const ChosenFrame& f : chosen) {
    EXPECT_TRUE(fs::exists(dir / "chosen" / f.name)) << f.name;
    EXPECT_NEAR(Sharpness(dir / "chosen" / f.name), f.sharpness, 1e-9 * f.sharpness);
  }
  EXPECT_GT(chosen[1].sharpness, 2 * Sharpness(dir / "frames/12.png")) << "sharper than its blurred neighbours";
  EXPECT_EQ(std::distance(fs::directory_iterator(dir / "chosen"), fs::directory_iterator()), 3) << "only the chosen frames";

  // In a workspace: the same video gives the same frames without choosing again.
  const fs::path frames = FramesFromVideo(dir / "ws", video.string(), 3);
  const auto first = testing::Snapshot(dir / "ws");
  ::testing::internal::CaptureStdout();
  FramesFromVideo(dir / "ws", video.string(), 3);
  EXPECT_EQ(::testing::internal::GetCapturedStdout(), "") << "chosen again";
  EXPECT_EQ(testing::Snapshot(dir / "ws"), first);
  EXPECT_EQ(Workspace(dir / "ws").ReadStage("video")->params["chosen"].size(), 3u);
  FramesFromVideo(dir / "ws", video.string(), 2);  // another count chooses again
  EXPECT_EQ(std::distance(fs::directory_iterator(frames), fs::directory_iterator()), 2);

  // Not a video: one error naming it, nothing written.
  testing::WriteBytes(dir / "notes.mp4", "these are not frames");
  testing::ExpectError([&] { FramesFromVideo(dir / "ws2", (dir / "notes.mp4").string(), 3); }, "notes.mp4: ffmpeg cannot read it");
  EXPECT_FALSE(fs::exists(dir / "ws2/input_frames"));
  o.frames = 1;
  testing::ExpectError([&] { ChooseVideoFrames(o); }, "--video-frames must be at least 2");
}

}  // namespace
}  // namespace sparsenvs
