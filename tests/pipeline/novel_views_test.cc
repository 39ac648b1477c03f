// The stages after normalize on a generated LLFF scene imported into a workspace: infer, render,
// eval, finetune and run, with what each writes, what a rerun skips, and refusals of bad input.
#include "pipeline/novel_views.h"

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
#include "pipeline/checkpoint.h"
#include "pipeline/import.h"
#include "pipeline/protocol.h"
#include "pipeline/training_data.h"
#include "pipeline/render_image.h"
#include "tests/pipeline/tiny_weights.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

// A workspace holding an imported 10-view LLFF scene (views 0 and 8 are test views) and tiny weights.
struct Fixture {
  testing::TempDir dir;
  std::string ws, ckpt;
  Fixture() {
    testing::WriteSyntheticLlffScene(dir / "scene", 10, 256, 192, 8);  // 32 x 24
    ImportLlffOptions import;
    import.scene = (dir / "scene").string();
    import.workspace = ws = (dir / "ws").string();
    import.factor = 8;
    ImportLlff(import);
    ckpt = testing::SaveTinyCheckpoint((dir / "tiny.ckpt").string());
  }
};

// A short fine-tune of the fixture's workspace: small batches, a checkpoint every 10 steps.
FinetuneOptions TinyFinetune(const std::string& ws, int steps) {
  FinetuneOptions o;
  o.workspace = ws;
  o.steps = steps;
  o.batch_rays = 32;
  o.checkpoint_every = 10;
  return o;
}

// PSNR written out from its definition, independent of pipeline/metrics.
double ReferencePsnr(const fs::path& a, const fs::path& b) {
  const cv::Mat x = cv::imread(a.string()), y = cv::imread(b.string());
  double se = 0;
  for (int r = 0; r < x.rows; ++r)
    for (int c = 0; c < x.cols * 3; ++c) {
      const double d = (x.ptr<uint8_t>(r)[c] - y.ptr<uint8_t>(r)[c]) / 255.0;
      se += d * d;
    }
  return -10 * std::log10(se / (x.rows * x.cols * 3));
}

TEST(NovelViewsTest, InferRenderEvalWriteEveryArtifact) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  RenderStageOptions r;
  r.workspace = f.ws;
  r.render_scale = 1;
  r.path_frames = 3;
  r.path_size = 32;
  RenderStage(r);
  EvalStage({f.ws, ""});
  const Workspace ws(f.ws);
  for (const char* p : {"model/features.ckpt", "renders/views/img_000.png", "renders/views/img_008_depth.png", "renders/path/002.png",
                        "renders/stills.json", "metrics/metrics.json", "metrics/per_view.csv", "metrics/report.html",
                        "metrics/views/img_008_error.png"})
    EXPECT_TRUE(fs::exists(ws.root() / p)) << p;
  if (testing::HaveProgram("ffmpeg")) {
    EXPECT_TRUE(fs::exists(ws.root() / "renders/path.mp4"));
  }
  const json metrics = json::parse(ReadFile(ws.MetricsDir() / "metrics.json"));
  EXPECT_EQ(metrics["targets"], "holdout");
  EXPECT_EQ(metrics["views"], 2);
  const cv::Mat render = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  EXPECT_EQ(render.cols, 32);
  EXPECT_EQ(render.rows, 24);
  // The metric agrees with PSNR computed here from the written PNGs (8-bit quantisation aside).
  const double reference = ReferencePsnr(ws.RendersDir() / "views/img_008.png", ws.MetricsDir() / "views/img_008_truth.png");
  EXPECT_NEAR(metrics["per_view"][1]["psnr"].get<double>(), reference, 0.05);
  const std::string html = ReadFile(ws.MetricsDir() / "report.html");
  EXPECT_NE(html.find("../renders/views/img_008.png"), std::string::npos);
  EXPECT_NE(html.find("views/img_008_error.png"), std::string::npos);
  // The depth map's caption gives the depths its colour scale spans, as the stills record them.
  const json view = json::parse(ReadFile(ws.RendersDir() / "stills.json"))["views"][1];
  EXPECT_LT(view["near"].get<double>(), view["far"].get<double>());
  char caption[128];
  std::snprintf(caption, sizeof(caption), "depth: red at %.3g, blue at %.3g", view["near"].get<double>(), view["far"].get<double>());
  EXPECT_NE(html.find(caption), std::string::npos) << caption;
}

// infer --feature-scale 2: feature maps of the sources enlarged twice (H/4 of 48 x 64), and render
// samples them: its stills equal those of a render that encodes the sources itself at that scale,
// and differ from the scale-1 render.
TEST(NovelViewsTest, InfersFeatureScaleReachesTheFeatureMapsAndTheRender) {
  Fixture f;
  const Workspace ws(f.ws);
  RenderStageOptions r;
  r.workspace = f.ws;
  r.render_scale = 1;
  r.path_frames = 0;
  Infer({f.ws, f.ckpt, 32, 1.0});
  RenderStage(r);
  const cv::Mat at_one = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  Infer({f.ws, f.ckpt, 32, 2.0});
  const Checkpoint features = LoadCheckpoint(ws.ModelDir() / "features.ckpt");
  EXPECT_EQ(features.meta["feature_scale"], 2.0);
  for (const auto& [name, map] : features.tensors) {
    EXPECT_EQ(map.size(1), 12) << name;  // 24 * 2 / 4
    EXPECT_EQ(map.size(2), 16) << name;  // 32 * 2 / 4
  }
  RenderStage(r);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["feature_scale"], 2.0);
  const cv::Mat cached = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  fs::remove(ws.ModelDir() / "features.ckpt");
  RenderStage(r);
  const cv::Mat encoded = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  EXPECT_EQ(cv::norm(cached, encoded, cv::NORM_INF), 0);
  EXPECT_GT(cv::norm(cached, at_one, cv::NORM_INF), 0);
  EXPECT_THROW((InferOptions{f.ws, f.ckpt, 32, 5.0}.Check()), Error);
  EXPECT_THROW((InferOptions{f.ws, f.ckpt, 32, 2.0, "jpeg"}.Check()), Error);

  // Working images of 16 x 12 from photos of 32 x 24: "photos" encodes the photos themselves at
  // twice the working size, "working" the working images enlarged.
  Scene s = ReadSceneJson(ws.CamerasPath());
  for (SceneView& v : s.views) v.source_image = ws.ImagePath(v.name);
  const TrainingScene photos = MakeTrainingScene(s, "photos", 32);
  ASSERT_EQ(photos.width(), 32);
  Network network = NetworkFromCheckpoint(LoadCheckpoint(f.ckpt), f.ckpt);
  network->eval();
  for (const char* source : {"photos", "working"}) {
    Infer({f.ws, f.ckpt, 16, 2.0, source});
    const Checkpoint maps = LoadCheckpoint(ws.ModelDir() / "features.ckpt");
    EXPECT_EQ(maps.meta["feature_source"], source);
    const torch::Tensor& map = maps.tensors.at("features/img_001.png");
    EXPECT_EQ(map.size(2), 8);  // 16 * 2 / 4
    const torch::Tensor own = EncodeView(network, photos.views[1], 1);
    const bool same = torch::allclose(map, own, 1e-5, 1e-6);
    EXPECT_EQ(same, std::string(source) == "photos") << source;
  }
}

// render --mirror-average against a second workspace that holds the mirrored scene, built here by
// hand (world x -> -x, images flipped, cx -> width - cx): each still is the mean of the plain
// render and the flipped render of the mirrored workspace, and each path frame the mean of the
// plain frame and the flipped render of that frame's camera reflected, in the mirrored scene.
TEST(NovelViewsTest, MirrorAverageMeansThePlainAndTheMirroredWorkspacesRenders) {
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

TEST(NovelViewsTest, WithoutFfmpegTheCameraPathBecomesAGif) {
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

// LPIPS itself needs weights we cannot download; what the project owns is the plumbing: a
// TorchScript module given the render and the truth as RGB [1,3,H,W] in [-1,1], its mean reported.
// Two stand-in modules whose values are computed here from the PNGs check scaling, order and layout.
TEST(NovelViewsTest, LpipsWeightsGetBothImagesAsRgbInMinusOneToOne) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  RenderStageOptions r;
  r.workspace = f.ws;
  r.render_scale = 1;
  r.path_frames = 0;
  RenderStage(r);
  const Workspace ws(f.ws);
  auto save_module = [&](const std::string& name, const std::string& forward) {
    torch::jit::Module m(name);
    m.define(forward);
    const std::string path = (f.dir / (name + ".pt")).string();
    m.save(path);
    return path;
  };
  // 1: the red channel's mean difference, a - b (render first).
  EvalStage({f.ws, save_module("red", "def forward(self, a, b):\n  return (a[:, 0] - b[:, 0]).mean()\n")});
  json metrics = json::parse(ReadFile(ws.MetricsDir() / "metrics.json"));
  const cv::Mat render = cv::imread((ws.RendersDir() / "views/img_008.png").string());
  const cv::Mat truth = cv::imread((ws.MetricsDir() / "views/img_008_truth.png").string());
  double red = 0, squared = 0;
  for (int y = 0; y < render.rows; ++y)
    for (int x = 0; x < render.cols; ++x) {
      const cv::Vec3b a = render.at<cv::Vec3b>(y, x), b = truth.at<cv::Vec3b>(y, x);  // BGR
      red += 2.0 * (a[2] - b[2]) / 255.0;
      for (int c = 0; c < 3; ++c) squared += std::pow(2.0 * (a[c] - b[c]) / 255.0, 2);
    }
  const int pixels = render.rows * render.cols;
  EXPECT_NEAR(metrics["per_view"][1]["lpips"].get<double>(), red / pixels, 1e-5);
  // 2: mean squared difference over [N,C,H,W] reduced to one value per image, as LPIPS returns.
  EvalStage({f.ws, save_module("mse", "def forward(self, a, b):\n  return ((a - b) ** 2).mean([1, 2, 3])\n")});
  metrics = json::parse(ReadFile(ws.MetricsDir() / "metrics.json"));
  EXPECT_NEAR(metrics["per_view"][1]["lpips"].get<double>(), squared / (3 * pixels), 1e-5);
  EXPECT_NE(ReadFile(ws.MetricsDir() / "per_view.csv").find(",lpips,"), std::string::npos);
  // A module that cannot take two images, and a file that is no module: one line naming the file.
  const std::string before = ReadFile(ws.MetricsDir() / "metrics.json");
  const std::string one_input = save_module("one", "def forward(self, a):\n  return a.mean()\n");
  testing::ExpectError([&] { EvalStage({f.ws, one_input}); }, one_input);
  testing::WriteBytes(f.dir / "junk.pt", "not a zip archive");
  testing::ExpectError([&] { EvalStage({f.ws, (f.dir / "junk.pt").string()}); }, "junk.pt");
  EXPECT_EQ(ReadFile(ws.MetricsDir() / "metrics.json"), before);
}

TEST(NovelViewsTest, WithoutHeldOutViewsEachSourceIsRenderedFromTheOthers) {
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

// Tiles of rays fit in half of the free memory; the per-ray figure is the bench's measurement
// (4096-ray tiles of 32 + 32 samples from 3 views held about 12 GB, i.e. ~2.9 MB per ray).
TEST(NovelViewsTest, RenderTilesShrinkToFitInHalfTheFreeMemory) {
  RenderOptions o;
  o.coarse_samples = 32, o.fine_samples = 32;
  const int64_t per_ray = RenderBytesPerRay(o, 3);
  EXPECT_NEAR(per_ray / 12e9 * 4096, 1.0, 0.1);
  EXPECT_EQ(ChunkForMemory(1024, per_ray, int64_t{64} << 30), 1024);  // plenty free: as asked
  EXPECT_EQ(ChunkForMemory(1024, per_ray, int64_t{1} << 30), static_cast<int>((int64_t{1} << 29) / per_ray));
  EXPECT_EQ(ChunkForMemory(1024, per_ray, 1000), kMinChunkRays);       // never below the floor
  EXPECT_EQ(ChunkForMemory(1024, per_ray, -1), 1024);                  // unknown: as asked
  EXPECT_GT(AvailableMemoryBytes(), 0);
}

// A scene of cameras that all look down world +z with image "up" along world -y (OpenCV axes:
// rotation = identity), spread over a small x-y grid, with the content at depth 5..10.
TrainingScene GridScene(SceneKind kind) {
  TrainingScene scene;
  scene.kind = kind;
  for (int i = 0; i < 6; ++i) {
    TrainingView v;
    v.name = "v" + std::to_string(i);
    v.cam_from_world.centre = Eigen::Vector3d(0.3 * (i % 3), 0.2 * (i / 3), 0);
    v.near = 5, v.far = 10;
    scene.views.push_back(v);
  }
  return scene;
}

TEST(NovelViewsTest, TheSpiralStaysUprightAndLooksAtTheScene) {
  const TrainingScene scene = GridScene(SceneKind::kForwardFacing);
  const std::vector<Rigid3> path = CameraPath(scene, {0, 1, 2, 3, 4, 5}, 12);
  ASSERT_EQ(path.size(), 12u);
  for (const Rigid3& c : path) {
    EXPECT_LT(c.OrthonormalityError(), 1e-12);
    EXPECT_NEAR(c.rotation.determinant(), 1, 1e-12);
    EXPECT_GT(c.ViewDirection().z(), 0.99);      // forward, like the sources
    EXPECT_GT(c.rotation.row(1).y(), 0.99);      // image down is world +y, like the sources: not upside down
    EXPECT_GT(c.rotation.row(0).x(), 0.99);      // image right is world +x: not mirrored
    EXPECT_LT(std::abs(c.centre.z()), 1.0);      // stays near the capture plane
    // Moves within the spread of the sources (radius: 90th percentile of their offsets).
    EXPECT_LT(std::abs(c.centre.x() - 0.3), 0.31);
    EXPECT_LT(std::abs(c.centre.y() - 0.1), 0.11);
  }
  EXPECT_GT((path[0].centre - path[3].centre).norm(), 0.05) << "the path should move";
}

TEST(NovelViewsTest, TheOrbitCirclesThePointTheCamerasLookAt) {
  TrainingScene scene;
  scene.kind = SceneKind::kObject;
  for (int i = 0; i < 8; ++i) {
    const double a = 2 * M_PI * i / 8;
    TrainingView v;
    v.name = "v" + std::to_string(i);
    const Eigen::Vector3d centre(4 * std::cos(a), -1.0, 4 * std::sin(a));  // 1 above the origin (world -y is up)
    const Eigen::Vector3d forward = (-centre).normalized(), down(0, 1, 0);
    const Eigen::Vector3d right = down.cross(forward).normalized();
    v.cam_from_world.rotation.row(0) = right.transpose();
    v.cam_from_world.rotation.row(1) = forward.cross(right).transpose();
    v.cam_from_world.rotation.row(2) = forward.transpose();
    v.cam_from_world.centre = centre;
    v.near = 2, v.far = 6;
    scene.views.push_back(v);
  }
  const std::vector<Rigid3> path = CameraPath(scene, {0, 1, 2, 3, 4, 5, 6, 7}, 10);
  for (const Rigid3& c : path) {
    EXPECT_NEAR((c.centre - Eigen::Vector3d(0, c.centre.y(), 0)).norm(), 4, 1e-6);  // radius 4 about the y axis
    EXPECT_NEAR(c.centre.y(), -1, 1e-6);                                             // at the cameras' height
    EXPECT_GT(c.ViewDirection().dot(-c.centre.normalized()), 1 - 1e-9);             // looking at the origin
    EXPECT_GT(c.rotation.row(1).y(), 0.9);                                           // upright
  }
}

TEST(NovelViewsTest, StagesAskedForBeforeTheirInputsSayWhatToRunFirst) {
  Fixture f;
  const auto before = testing::Snapshot(f.ws);
  testing::ExpectError([&] { RenderStage({f.ws}); }, "sparsenvs infer");
  testing::ExpectError([&] { EvalStage({f.ws, ""}); }, "sparsenvs render");
  testing::ExpectError([&] { Finetune({f.ws}); }, "sparsenvs infer");
  EXPECT_EQ(testing::Snapshot(f.ws), before);
  // Weights of another format version.
  std::string bytes = ReadFile(f.ckpt);
  const size_t at = bytes.find("\"version\":1");
  ASSERT_NE(at, std::string::npos);
  bytes[at + 10] = '7';
  testing::WriteBytes(f.dir / "future.ckpt", bytes);
  testing::ExpectError([&] { Infer({f.ws, (f.dir / "future.ckpt").string(), 32}); }, "future.ckpt");
  EXPECT_EQ(testing::Snapshot(f.ws), before);
  testing::ExpectError([&] { Infer({(f.dir / "nowhere").string(), f.ckpt, 32}); }, "scene");
}

TEST(NovelViewsTest, FinetuneNeedsTwoViewsAndContinuesWhereItStopped) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  FinetuneOptions o = TinyFinetune(f.ws, 20);
  Finetune(o);
  const fs::path tuned = fs::path(f.ws) / "model/finetune/latest.ckpt";
  EXPECT_EQ(LoadCheckpoint(tuned).meta["step"], 20);
  o.steps = 30;  // more steps continue the same run
  Finetune(o);
  EXPECT_EQ(LoadCheckpoint(tuned).meta["step"], 30);
  const std::string log = ReadFile(fs::path(f.ws) / "model/finetune/train_log.csv");
  EXPECT_NE(log.find("\n30,"), std::string::npos);
  EXPECT_NE(log.find("\n10,"), std::string::npos);

  // One source view only.
  const Workspace ws(f.ws);
  json scene = json::parse(ReadFile(ws.CamerasPath()));
  json one = scene;
  one["views"] = json::array({scene["views"][1], scene["views"][0]});  // a source and a test view
  WriteFileAtomic(ws.CamerasPath(), one.dump());
  testing::ExpectError([&] { Finetune(o); }, "at least 2");
}

// With three source views each fine-tune target has two sources, render three: only the colour head
// learns unless --learn says otherwise; with more views every module learns.
TEST(NovelViewsTest, FinetuneOnThreeViewsLearnsOnlyTheColourHeadUnlessTold) {
  Fixture f;
  const Workspace ws(f.ws);
  json scene = json::parse(ReadFile(ws.CamerasPath()));
  json three = scene;
  three["views"] = json::array({scene["views"][0], scene["views"][1], scene["views"][2], scene["views"][3]});  // a test view, 3 sources
  WriteFileAtomic(ws.CamerasPath(), three.dump());
  Infer({f.ws, f.ckpt, 32});
  FinetuneOptions o = TinyFinetune(f.ws, 10);
  const fs::path tuned = fs::path(f.ws) / "model/finetune/latest.ckpt";
  Finetune(o);
  const Checkpoint base = LoadCheckpoint(f.ckpt), colour = LoadCheckpoint(tuned);
  EXPECT_EQ(colour.meta["options"]["learn"], kColourHead);
  EXPECT_TRUE(torch::equal(base.tensors.at("model/density_mlp.0.weight"), colour.tensors.at("model/density_mlp.0.weight")));
  EXPECT_FALSE(torch::equal(base.tensors.at("model/color_in.weight"), colour.tensors.at("model/color_in.weight")));
  o.learn = "all";  // another setting: the run starts over, every module learning
  Finetune(o);
  const Checkpoint all = LoadCheckpoint(tuned);
  EXPECT_FALSE(all.meta["options"].contains("learn"));
  EXPECT_FALSE(torch::equal(base.tensors.at("model/density_mlp.0.weight"), all.tensors.at("model/density_mlp.0.weight")));
  EXPECT_EQ(ws.ReadStage("finetune")->params.count("learn"), 0u);
  // A misspelt module is refused before the run so far is replaced.
  const auto before = testing::Snapshot(f.ws);
  o.learn = "colour_mlp";
  testing::ExpectError([&] { Finetune(o); }, "no module 'colour_mlp'");
  EXPECT_EQ(testing::Snapshot(f.ws), before);
}

TEST(NovelViewsTest, RunSkipsWhatIsUpToDateAndRerunsWhatAnOptionChanged) {
  Fixture f;
  RunOptions o;
  o.workspace = f.ws;
  o.checkpoint = f.ckpt;
  o.resolution = 32;
  o.path_frames = 0;
  RunPipeline(o);
  const Workspace ws(f.ws);
  const std::string infer_done = ws.ReadStage("infer")->finished_at, render_done = ws.ReadStage("render")->finished_at;
  const auto after_first = testing::Snapshot(f.ws);
  ::testing::internal::CaptureStdout();
  RunPipeline(o);
  EXPECT_NE(::testing::internal::GetCapturedStdout().find("nothing to do"), std::string::npos);
  EXPECT_EQ(testing::Snapshot(f.ws), after_first);
  o.render_scale = 1;  // a render option: render and eval run again, infer does not
  RunPipeline(o);
  EXPECT_EQ(ws.ReadStage("infer")->finished_at, infer_done);
  EXPECT_NE(ws.ReadStage("render")->params["render_scale"], 0.5);
  o.feature_scale = 1.5;  // an infer option: infer and every later stage run again
  RunPipeline(o);
  EXPECT_EQ(ws.ReadStage("infer")->params["feature_scale"], 1.5);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["feature_scale"], 1.5);
  // --mirror-average is a render option, both ways; a render recorded without it counts as off.
  const std::string infer_now = ws.ReadStage("infer")->finished_at;
  o.mirror_average = true;
  RunPipeline(o);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["mirror_average"], true);
  EXPECT_EQ(json::parse(ReadFile(ws.MetricsDir() / "metrics.json"))["mirror_average"], true);
  EXPECT_EQ(ws.ReadStage("infer")->finished_at, infer_now);
  o.mirror_average = false;
  RunPipeline(o);
  EXPECT_EQ(json::parse(ReadFile(ws.RendersDir() / "stills.json"))["mirror_average"], false);
  EXPECT_FALSE(ws.ReadStage("render")->params.contains("mirror_average"));
  ::testing::internal::CaptureStdout();
  RunPipeline(o);
  EXPECT_NE(::testing::internal::GetCapturedStdout().find("nothing to do"), std::string::npos);
  // A removed output is noticed.
  fs::remove(ws.MetricsDir() / "metrics.json");
  RunPipeline(o);
  EXPECT_TRUE(fs::exists(ws.MetricsDir() / "metrics.json"));
  (void)render_done;
}

// Runs the rest of a scope in another working directory.
class InDirectory {
 public:
  explicit InDirectory(const fs::path& dir) : before_(fs::current_path()) { fs::current_path(dir); }
  ~InDirectory() { fs::current_path(before_); }

 private:
  fs::path before_;
};

// infer given weights by a relative path: the stages after it, run from another directory, still
// find them; `run` from the first directory finds the workspace up to date; the default weights are
// found from any directory.
TEST(NovelViewsTest, StagesAfterInferFindItsWeightsFromAnyDirectory) {
  Fixture f;
  {
    InDirectory in(f.dir.path());
    Infer({f.ws, "tiny.ckpt", 32});
  }
  const Workspace ws(f.ws);
  EXPECT_EQ(ws.ReadStage("infer")->params["checkpoint"], "tiny.ckpt");
  EXPECT_EQ(fs::path(ws.ReadStage("infer")->params["weights_path"].get<std::string>()), fs::absolute(f.ckpt).lexically_normal());
  {
    InDirectory in(f.dir / "scene");
    ASSERT_FALSE(fs::exists("tiny.ckpt"));
    FinetuneOptions t = TinyFinetune(f.ws, 10);
    EXPECT_NO_THROW(Finetune(t));
    EXPECT_EQ(fs::path(ws.ReadStage("finetune")->params["base"].get<std::string>()), fs::absolute(f.ckpt).lexically_normal());
    RenderStageOptions r;
    r.workspace = f.ws;
    r.path_frames = 0;
    EXPECT_NO_THROW(RenderStage(r));
    EXPECT_TRUE(fs::exists(ws.RendersDir() / "views/img_008.png"));
    const std::string located = LocateWeights(kDefaultCheckpoint);
    EXPECT_TRUE(fs::path(located).is_absolute()) << located;
    EXPECT_TRUE(fs::exists(located)) << located;
    EXPECT_EQ(LocateWeights("tiny.ckpt"), "tiny.ckpt");  // not found: as given, for the caller's error
  }
  InDirectory in(f.dir.path());
  RunOptions o;
  o.workspace = f.ws;
  o.checkpoint = "tiny.ckpt";
  o.resolution = 32;
  o.path_frames = 0;
  ::testing::internal::CaptureStdout();
  RunPipeline(o);
  const std::string out = ::testing::internal::GetCapturedStdout();
  EXPECT_NE(out.find("run: infer is up to date"), std::string::npos) << out;
}

}  // namespace
}  // namespace sparsenvs
