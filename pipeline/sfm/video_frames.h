#pragma once
// A video as the photos sfm starts from: frames through ffmpeg, a few sharp ones spread over it.
#include <filesystem>
#include <string>
#include <vector>

namespace sparsenvs {

struct VideoFrameOptions {
  std::string video;    // any file ffmpeg reads
  std::string out;      // folder the chosen frames are written to (replaced)
  int frames = 3;       // how many to keep (2 or more)
  int candidates = 60;  // frames taken evenly over the video to choose from
  void Check() const;
};

struct ChosenFrame {
  std::string name;   // the file written into `out`: frame_<seconds, 3 decimals>.png
  double seconds = 0;  // its time in the video
  double sharpness = 0;  // variance of the Laplacian of its grey image (higher: sharper)
};

// The rule, as the record and the output say it.
constexpr char kVideoFrameRule[] =
    "of 60 frames evenly over the video, the sharpest (variance of the Laplacian) in the middle half of each of as many equal spans "
    "of time as frames asked for";
// The rule: `candidates` frames evenly over the video, the video cut into `frames` spans of equal
// time, and in the middle half of each span its sharpest frame (motion blur and defocus lower the
// variance of the Laplacian), so that the frames are sharp and spread over the camera's motion, at
// least half a span apart. Writes them as
// PNG (staged, then swapped in) and returns them in time order. Throws sparsenvs::Error naming the
// video when ffmpeg cannot read it or it holds fewer frames than asked for.
std::vector<ChosenFrame> ChooseVideoFrames(const VideoFrameOptions& options);

// The frames of `video` as a workspace's photos, in <ws>/input_frames/: chosen by ChooseVideoFrames
// and recorded as the workspace's "video" stage (the frames chosen, their times and sharpness), or,
// when that record is up to date for the same video and frame count, the frames chosen before.
// Returns the folder.
std::filesystem::path FramesFromVideo(const std::filesystem::path& workspace, const std::string& video, int frames);

// Variance of the Laplacian of an 8-bit image's grey values.
double Sharpness(const std::filesystem::path& image);

}  // namespace sparsenvs
