// The render stage: its targets, the mirrored average, and the GIF when there is no ffmpeg.
#include "pipeline/stages/render_stage.h"

#include <gtest/gtest.h>
#include <torch/script.h>
#include <Eigen/Geometry>
#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include "io/atomic_file.h"
#include "io/check.h"
#include "io/scene.h"
#include "io/workspace.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/render_image.h"
#include "pipeline/render/training_data.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"
#include "pipeline/sfm/import.h"
#include "tests/pipeline/stages/workspace_fixture.h"
#include "tests/pipeline/tiny_weights.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using fixtures::Fixture;

// render --mirror-average against a second workspace that holds the mirrored scene, built here by
// hand (world x -> -x, images flipped, cx -> width - cx): each still is the mean of the plain
// render and the flipped render of the mirrored workspace, and each path frame the mean of the
// plain frame and the flipped render of that frame's camera reflected, in the mirrored scene.
TEST(RenderStageTest, MirrorAverageMeansThePlainAndTheMirroredWorkspacesRenders) {
  Fixture f;
  const Workspace ws(f.ws);
  // The tiny random weights blend nearly uniformly and render almost mirror-symmetric images (within
  // a level of 8 bits); doubled they are far from it (up to ~45 levels), so that the average shows in
  // the PNGs. (Scaled by 4 they are chaotic: the input's memory layout alone moves a render by 7 levels.)
  {
    Checkpoint c = LoadCheckpoint(f.ckpt);
    for (auto& [name, t] : c.tensors) t = t * 2;
    SaveCheckpoint(c, f.ckpt);
  }
  const fs::path mirror_root = f.dir / "mirror";
  fs::copy(f.ws, mirror_root, fs::copy_options::recursive);
  const Workspace mirror_ws(mirror_root);
  const Eigen::Matrix3d s = Eigen::Vector3d(-1, 1, 1).asDiagonal();
  Scene scene = ReadSceneJson(mirror_ws.CamerasPath());
  for (SceneView& v : scene.views) {
    v.camera.cx = v.camera.width - v.camera.cx;
    v.source_camera.cx = v.source_camera.width - v.source_camera.cx;
    v.cam_from_world.rotation = s * v.cam_from_world.rotation * s;
    v.cam_from_world.centre = s * v.cam_from_world.centre;
    const fs::path image = mirror_ws.ImagePath(v.name);
    cv::Mat pixels = cv::imread(image.string(), cv::IMREAD_UNCHANGED), flipped;
    cv::flip(pixels, flipped, 1);
    ASSERT_TRUE(cv::imwrite(image.string(), flipped));
  }
  WriteSceneJson(scene, mirror_ws.CamerasPath());

  RenderStageOptions r;
  r.render_scale = 1;
  r.path_render_scale = 1;
  r.surface_samples = r.surface_context = 0;  // the weights' samples, as the frames are rendered by hand below
  r.path_frames = 2;
  r.path_size = 32;
  auto render = [&](const std::string& workspace, bool mirror_average) {
    r.workspace = workspace;
    r.mirror_average = mirror_average;
    Infer({workspace, f.ckpt, 32});
    RenderStage(r);
    const Workspace w(workspace);
    return std::vector<cv::Mat>{cv::imread((w.RendersDir() / "views/img_008.png").string()),
                                cv::imread((w.RendersDir() / "path/000.png").string()),
                                cv::imread((w.RendersDir() / "path/001.png").string())};
  };
  const std::vector<cv::Mat> plain = render(f.ws, false), averaged = render(f.ws, true), reflected = render(mirror_root.string(), false);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["mirror_average"], true);
  auto mean_with_flipped = [](const cv::Mat& a, const cv::Mat& b) {
    cv::Mat flipped, mean;
    cv::flip(b, flipped, 1);
    cv::addWeighted(a, 0.5, flipped, 0.5, 0, mean, CV_32F);
    return mean;
  };
  // Stills: 8-bit rounding of three PNGs apart, at most one level.
  cv::Mat still;
  averaged[0].convertTo(still, CV_32F);
  EXPECT_LE(cv::norm(still, mean_with_flipped(plain[0], reflected[0]), cv::NORM_INF), 1.0);
  EXPECT_GT(cv::norm(averaged[0], plain[0], cv::NORM_INF), 2) << "a random network is not mirror-symmetric";

  // Path frames: the frame's camera reflected by hand, rendered in the mirrored scene as render does.
  const Checkpoint checkpoint = LoadCheckpoint(f.ckpt);
  Network network = NetworkFromCheckpoint(checkpoint, f.ckpt);
  network->eval();
  Scene plain_scene = ReadSceneJson(ws.CamerasPath());
  for (SceneView& v : plain_scene.views) v.source_image = ws.ImagePath(v.name);
  for (SceneView& v : scene.views) v.source_image = mirror_ws.ImagePath(v.name);
  const TrainingScene a = MakeTrainingScene(plain_scene, "plain", 32), m = MakeTrainingScene(scene, "mirror", 32);
  std::vector<int> train;
  double near = 1e300, far = 0;
  for (size_t i = 0; i < m.views.size(); ++i)
    if (m.views[i].split == "train") {
      train.push_back(static_cast<int>(i));
      near = std::min(near, RayRange(m.views[i]).first), far = std::max(far, RayRange(m.views[i]).second);
    }
  FeatureCache cache;
  const SourceViews sources = cache.Sources(network, m, train, kDefaultFeatureScale);
  RenderOptions options;
  options.coarse_samples = checkpoint.config.coarse_samples;
  options.fine_samples = checkpoint.config.fine_samples;
  options.inverse_depth = true;
  options.termination = r.termination;
  const std::vector<Rigid3> path = CameraPath(a, train, 2);
  for (int frame = 0; frame < 2; ++frame) {
    Camera camera = m.views[train.front()].camera.Scaled(32, 24);
    Rigid3 pose = path[frame];
    pose.rotation = s * pose.rotation * s;
    pose.centre = s * pose.centre;
    const RenderedImage in_mirror = RenderImage(network, sources, ToTensors(camera, pose), 32, 24, near, far, options, 1024);
    cv::Mat as_png, got;
    in_mirror.rgb.convertTo(as_png, CV_8UC3, 255);
    cv::cvtColor(as_png, as_png, cv::COLOR_RGB2BGR);
    averaged[1 + frame].convertTo(got, CV_32F);
    EXPECT_LE(cv::norm(got, mean_with_flipped(plain[1 + frame], as_png), cv::NORM_INF), 1.0) << "frame " << frame;
  }
}

// PATH pointed at an empty folder for the life of the object (ffmpeg, colmap, ... are not found).
class NoProgramsOnPath {
 public:
  NoProgramsOnPath() : saved_(std::getenv("PATH") ? std::getenv("PATH") : "") { setenv("PATH", empty_.path().c_str(), 1); }
  ~NoProgramsOnPath() { setenv("PATH", saved_.c_str(), 1); }

 private:
  testing::TempDir empty_;
  std::string saved_;
};

TEST(RenderStageTest, WithoutFfmpegTheCameraPathBecomesAGif) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  RenderStageOptions r;
  r.workspace = f.ws;
  r.path_frames = 4;
  r.path_size = 32;
  {
    NoProgramsOnPath no_ffmpeg;
    RenderStage(r);
  }
  EvalStage({f.ws, ""});
  const Workspace ws(f.ws);
  EXPECT_FALSE(fs::exists(ws.RendersDir() / "path.mp4"));
  const std::string gif = ReadFile(ws.RendersDir() / "path.gif");
  EXPECT_EQ(gif.substr(0, 6), "GIF89a");
  // Four frames: four image descriptors after four graphic-control blocks.
  size_t frames = 0;
  for (size_t at = gif.find("\x21\xf9\x04"); at != std::string::npos; at = gif.find("\x21\xf9\x04", at + 1)) ++frames;
  EXPECT_EQ(frames, 4u);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["video"], "path.gif");
  EXPECT_NE(ReadFile(ws.MetricsDir() / "report.html").find("<img src=\"../renders/path.gif\">"), std::string::npos);
  r.video = "mp4";
  NoProgramsOnPath no_ffmpeg;
  testing::ExpectError([&] { RenderStage(r); }, "ffmpeg");
  EXPECT_TRUE(fs::exists(ws.RendersDir() / "path.gif")) << "a failed render keeps the previous renders";
}

TEST(RenderStageTest, WithoutHeldOutViewsEachSourceIsRenderedFromTheOthers) {
  Fixture f;
  // Mark every view a source: the views.json split is what import wrote; rewrite it in the scene.
  const Workspace ws(f.ws);
  json scene = json::parse(ReadFile(ws.CamerasPath()));
  for (auto& v : scene["views"]) v["split"] = "train";
  json trimmed = scene;
  trimmed["views"] = json::array({scene["views"][1], scene["views"][2], scene["views"][3]});
  WriteFileAtomic(ws.CamerasPath(), trimmed.dump());
  Infer({f.ws, f.ckpt, 32});
  RenderStageOptions r;
  r.workspace = f.ws;
  r.path_frames = 0;
  RenderStage(r);
  const json stills = json::parse(ReadFile(ws.RendersDir() / "stills.json"));
  ASSERT_EQ(stills["views"].size(), 3u);
  EXPECT_EQ(stills["views"][0]["target"], "leave-one-out");
  EXPECT_EQ(stills["views"][0]["sources"].size(), 2u);
  for (const auto& s : stills["views"][0]["sources"]) EXPECT_NE(s, stills["views"][0]["view"]);
}

}  // namespace
}  // namespace sparsenvs
