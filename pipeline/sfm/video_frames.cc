#include "pipeline/sfm/video_frames.h"

#include <algorithm>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/digest.h"
#include "pipeline/common/colmap_runner.h"
#include "pipeline/common/stage.h"

namespace sparsenvs {
namespace fs = std::filesystem;

void VideoFrameOptions::Check() const {
  if (video.empty()) throw Error("missing --input-video");
  if (frames < 2) throw Error("--video-frames must be at least 2");
  if (candidates < frames) throw Error("the candidates must be at least as many as the frames kept");
}

double Sharpness(const fs::path& image) {
  const cv::Mat grey = cv::imread(image.string(), cv::IMREAD_GRAYSCALE);
  if (grey.empty()) throw Error(Msg() << image.string() << ": cannot read the frame");
  cv::Mat laplacian;
  cv::Laplacian(grey, laplacian, CV_64F);
  cv::Scalar mean, deviation;
  cv::meanStdDev(laplacian, mean, deviation);
  return deviation[0] * deviation[0];
}

namespace {

// The last line ffmpeg wrote (its reason, when it fails): the log is in the staged folder, which goes.
std::string LastLine(const fs::path& log) {
  std::string text = ReadFile(log);
  while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
  return text.substr(text.find_last_of('\n') + 1);
}

// The video's duration in seconds, from ffprobe.
double Duration(const fs::path& video, const fs::path& log) {
  const ProcessResult r = RunProcess({"ffprobe", "-v", "error", "-show_entries", "format=duration", "-of", "csv=p=0", video.string()}, log);
  const std::string text = ReadFile(log);
  const size_t line = text.find('\n');
  double seconds = 0;
  if (r.exit_status != 0 || line == std::string::npos || std::sscanf(text.c_str() + line + 1, "%lf", &seconds) != 1 || !(seconds > 0))
    throw Error(Msg() << video.string() << ": ffmpeg cannot read it as a video (" << LastLine(log) << ")");
  return seconds;
}

}  // namespace

std::vector<ChosenFrame> ChooseVideoFrames(const VideoFrameOptions& o) {
  o.Check();
  if (!fs::is_regular_file(o.video)) throw Error(Msg() << o.video << ": no such video file");
  StagedDirectory staged(o.out);
  const fs::path log = staged / "ffmpeg.log", candidates = staged / "candidates";
  fs::create_directories(candidates);
  const double duration = Duration(o.video, log);
  // Evenly spaced in time: ffmpeg's fps filter at candidates / duration frames a second.
  char rate[32];
  std::snprintf(rate, sizeof rate, "fps=%.6f", o.candidates / duration);
  const ProcessResult r = RunProcess({"ffmpeg", "-v", "error", "-i", o.video, "-vf", rate, "-frames:v", std::to_string(o.candidates),
                                      (candidates / "%04d.png").string()},
                                     log);
  std::vector<fs::path> files;
  if (r.exit_status == 0)
    for (const auto& entry : fs::directory_iterator(candidates)) files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  if (static_cast<int>(files.size()) < o.frames)
    throw Error(Msg() << o.video << ": ffmpeg gave " << files.size() << " frames, fewer than the " << o.frames << " asked for ("
                      << LastLine(log) << ")");
  std::vector<ChosenFrame> chosen;
  const double step = duration / files.size();
  for (int span = 0; span < o.frames; ++span) {
    // The middle half of the span: chosen frames are at least half a span apart.
    const size_t first = files.size() * span / o.frames, last = files.size() * (span + 1) / o.frames;
    const size_t begin = first + (last - first) / 4, end = std::max(begin + 1, last - (last - first) / 4);
    ChosenFrame best;
    size_t best_index = begin;
    for (size_t i = begin; i < end; ++i) {
      const double sharpness = Sharpness(files[i]);
      if (i == begin || sharpness > best.sharpness) best.sharpness = sharpness, best_index = i;
    }
    best.seconds = (best_index + 0.5) * step;
    char name[48];
    std::snprintf(name, sizeof name, "frame_%09.3f.png", best.seconds);
    best.name = name;
    fs::rename(files[best_index], staged / best.name);
    chosen.push_back(best);
  }
  fs::remove_all(candidates);
  fs::remove(log);
  staged.Commit();
  return chosen;
}

namespace {

// The video stage's record: how many frames were asked for (the video itself is its input).
struct VideoRecord {
  int frames = 0;
  template <typename F>
  static void Fields(F&& f) {
    f("frames", &VideoRecord::frames, Recorded::kAlways);
  }
};

}  // namespace

fs::path FramesFromVideo(const fs::path& workspace, const std::string& video, int frames) {
  const StageStart start(workspace);
  const Workspace& ws = start.ws;
  const fs::path dir = ws.root() / "input_frames";
  if (!fs::is_regular_file(video)) throw Error(Msg() << video << ": no such video file");
  const std::map<std::string, std::string> inputs = {{fs::absolute(video).lexically_normal().string(), DigestFile(video)}};
  if (StageUpToDate(ws, StageName::kVideo, VideoRecord{frames}, &inputs)) return dir;
  const std::vector<ChosenFrame> chosen = ChooseVideoFrames({video, dir.string(), frames});
  nlohmann::json params = RecordParams(VideoRecord{frames}), list = nlohmann::json::array();
  std::string said;
  for (const ChosenFrame& f : chosen) {
    list.push_back({{"name", f.name}, {"seconds", f.seconds}, {"sharpness", f.sharpness}});
    said += (said.empty() ? "" : ", ") + f.name;
  }
  params["chosen"] = list;
  StageRecord record = DoneRecord(ws, params, inputs, {dir}, start.timer);
  record.message = "chose " + said + ": " + kVideoFrameRule;
  ws.WriteStage(StageName::kVideo, record);
  std::printf("video: %s: chose %s (%s)\n", video.c_str(), said.c_str(), kVideoFrameRule);
  return dir;
}

}  // namespace sparsenvs
