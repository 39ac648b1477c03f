// render --cameras: the workspace's own cameras, exported and read back, render exactly the stills;
// nerfstudio's camera_path.json reads back to the same poses; bad camera files are refused, naming
// the field, with nothing written.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <nlohmann/json.hpp>

#include "io/atomic_file.h"
#include "io/depth_io.h"
#include "io/scene.h"
#include "io/transforms_json.h"
#include "io/workspace.h"
#include "pipeline/common/stage.h"
#include "pipeline/stages/camera_path.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/sfm/export.h"
#include "tests/pipeline/stages/workspace_fixture.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using fixtures::Fixture;

double PoseDifference(const Rigid3& a, const Rigid3& b) {
  return std::max((a.rotation - b.rotation).cwiseAbs().maxCoeff(), (a.centre - b.centre).cwiseAbs().maxCoeff());
}

TEST(RenderCamerasTest, ExportedCamerasRenderExactlyTheStills) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  RenderStageOptions r;
  r.workspace = f.ws;
  r.path_frames = 0;
  RenderStage(r);
  const Workspace ws(f.ws);
  const std::string stage_record = ws.ReadStage("render")->finished_at;
  ExportOptions e;
  e.workspace = f.ws;
  e.format = "transforms";
  const fs::path exported = fs::path(Export(e)) / "transforms.json";
  // Self-contained: the images beside the file, as nerfstudio's data folders hold them.
  EXPECT_EQ(LoadTransformsScene(exported).views.size(), ReadSceneJson(ws.CamerasPath()).views.size());

  r.cameras = exported.string();
  r.cameras_name = "exported";
  RenderStage(r);
  const fs::path out = ws.RendersDir() / "exported";
  const Scene scene = ReadSceneJson(ws.CamerasPath());
  const Scene rendered = ReadSceneJson(out / "cameras.json");
  ASSERT_EQ(rendered.views.size(), scene.views.size());
  int compared = 0;
  for (size_t i = 0; i < scene.views.size(); ++i) {
    // The poses come back to rounding (the file holds OpenGL camera-to-world matrices).
    EXPECT_LT(PoseDifference(rendered.views[i].cam_from_world, scene.views[i].cam_from_world), 1e-9) << scene.views[i].name;
    if (scene.views[i].split != "test") continue;
    // A held-out view's still and the same camera from the file: the same pixels, byte for byte.
    const std::string stem = fs::path(scene.views[i].name).stem().string();
    char frame[24];
    std::snprintf(frame, sizeof(frame), "%04zu", i);
    EXPECT_EQ(ReadFile(out / (std::string(frame) + ".png")), ReadFile(renders_layout::Still(ws.RendersDir(), stem))) << stem;
    EXPECT_EQ(ReadFile(out / (std::string(frame) + "_depth.png")), ReadFile(renders_layout::Depth(ws.RendersDir(), stem))) << stem;
    ++compared;
  }
  EXPECT_EQ(compared, 2);
  EXPECT_TRUE(fs::exists(out / "exported.mp4") || fs::exists(out / "exported.gif")) << "10 cameras make a video";
  EXPECT_TRUE(fs::exists(renders_layout::Stills(ws.RendersDir()))) << "the stills stay";
  EXPECT_EQ(ws.ReadStage("render")->finished_at, stage_record) << "the render stage's record stays";
}

TEST(RenderCamerasTest, NerfstudioCameraPathReadsBackToTheSamePoses) {
  Fixture f;
  const Workspace ws(f.ws);
  const Scene scene = ReadSceneJson(ws.CamerasPath());
  const Camera& c = scene.views[0].camera;
  json path = json::array();
  for (const SceneView& v : scene.views) {
    const Eigen::Matrix4d m = OpenGlCamToWorld(v.cam_from_world);
    json flat = json::array();
    for (int r = 0; r < 4; ++r)
      for (int k = 0; k < 4; ++k) flat.push_back(m(r, k));
    path.push_back({{"camera_to_world", flat}, {"fov", 2 * std::atan(0.5 * c.height / c.fy) * 180 / M_PI},
                    {"aspect", static_cast<double>(c.width) / c.height}});
  }
  const fs::path file = f.dir / "camera_path.json";
  WriteFileAtomic(file, json{{"camera_type", "perspective"}, {"render_width", c.width}, {"render_height", c.height}, {"camera_path", path}}
                            .dump());
  const std::vector<CameraFrame> frames = ReadCameraFile(file);
  ASSERT_EQ(frames.size(), scene.views.size());
  for (size_t i = 0; i < frames.size(); ++i) {
    EXPECT_LT(PoseDifference(frames[i].cam_from_world, scene.views[i].cam_from_world), 1e-9) << i;
    EXPECT_NEAR(frames[i].camera.fy, c.fy, 1e-9 * c.fy);
    EXPECT_EQ(frames[i].camera.width, c.width);
    EXPECT_EQ(frames[i].near, 0) << "a camera path has no bounds";
  }
  // Rendered: one frame per entry, bounds from the sources.
  Infer({f.ws, f.ckpt, 32});
  RenderStageOptions r;
  r.workspace = f.ws;
  r.cameras = file.string();
  RenderStage(r);
  const Scene rendered = ReadSceneJson(ws.RendersDir() / "camera_path/cameras.json");
  ASSERT_EQ(rendered.views.size(), scene.views.size());
  EXPECT_TRUE(fs::exists(ws.RendersDir() / "camera_path/0009.png"));
  double near = 1e300, far = 0;
  for (const SceneView& v : scene.views)
    if (v.split == "train") near = std::min(near, v.near), far = std::max(far, v.far);
  EXPECT_DOUBLE_EQ(rendered.views[0].near, near);
  EXPECT_DOUBLE_EQ(rendered.views[0].far, far);
}

// The stage's camera path comes out as nerfstudio's camera_path.json, which reads back to the
// path's own poses and renders again with --cameras.
TEST(RenderCamerasTest, ThePathJsonIsTheRenderedPathAndRendersAgain) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  RenderStageOptions r;
  r.workspace = f.ws;
  r.path_frames = 4;
  r.path_size = 32;
  r.path = "through-sources";
  RenderStage(r);
  const Workspace ws(f.ws);
  const std::vector<CameraFrame> frames = ReadCameraFile(renders_layout::PathJson(ws.RendersDir()));
  const TrainingScene scene = WorkspaceScene(ws, 32);
  const std::vector<Rigid3> path = CameraPath(scene, ViewsOfSplit(scene, "train"), 4, "through-sources");
  ASSERT_EQ(frames.size(), path.size());
  for (size_t i = 0; i < path.size(); ++i) EXPECT_LT(PoseDifference(frames[i].cam_from_world, path[i]), 1e-9) << i;
  EXPECT_EQ(frames[0].camera.width, 32);
  EXPECT_NEAR(frames[0].camera.fy, scene.views[0].camera.fy, 1e-9 * scene.views[0].camera.fy);
  r.cameras = renders_layout::PathJson(ws.RendersDir()).string();
  RenderStage(r);
  EXPECT_TRUE(fs::exists(ws.RendersDir() / "path_cameras/0003.png"));
  EXPECT_TRUE(fs::exists(ws.RendersDir() / "path/003.png")) << "the path's own frames stay";
  EXPECT_TRUE(fs::exists(renders_layout::PathJson(ws.RendersDir())));
  // The cameras' render is not the render stage's output: the stage stays up to date, and rendering
  // the stills again (here without a path) keeps it, while the old path's frames go.
  RenderStageOptions again = r;
  again.cameras.clear();
  EXPECT_TRUE(StageUpToDate(ws, StageName::kRender, RenderRecord::Of(again, ActiveWeights(ws, "render").digest), nullptr));
  const std::string frame = ReadFile(ws.RendersDir() / "path_cameras/0003.png");
  again.path_frames = 0;
  RenderStage(again);
  EXPECT_EQ(ReadFile(ws.RendersDir() / "path_cameras/0003.png"), frame);
  EXPECT_FALSE(fs::exists(ws.RendersDir() / "path/003.png"));
  EXPECT_TRUE(StageUpToDate(ws, StageName::kRender, RenderRecord::Of(again, ActiveWeights(ws, "render").digest), nullptr));
}

TEST(RenderCamerasTest, BadCameraFilesAreRefusedNamingTheFieldWithNothingWritten) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  const Workspace ws(f.ws);
  const auto before = testing::Snapshot(ws.root());
  const std::string pose = "[[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]";
  const std::string flat = "[1,0,0,0, 0,1,0,0, 0,0,1,4, 0,0,0,1]";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {R"({"w": 32, "h": 24, "fl_x": 30, "frames": [{"transform_matrix": [[NaN,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]})", "malformed JSON"},
      {R"({"w": 32, "h": 24, "fl_x": 30, "frames": [{"transform_matrix": [[2,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]})", "not a rigid"},
      {R"({"w": 32, "h": 24, "fl_x": 0, "frames": [{"transform_matrix": )" + pose + "}]}", "'fl_x' must be positive"},
      {R"({"w": 32, "h": 24, "fl_x": -5, "frames": [{"transform_matrix": )" + pose + "}]}", "'fl_x' must be positive"},
      {R"({"w": 100000, "h": 24, "fl_x": 30, "frames": [{"transform_matrix": )" + pose + "}]}", "above the limit"},
      {R"({"w": 32, "h": 24, "fl_x": "30", "frames": [{"transform_matrix": )" + pose + "}]}", "'fl_x' is not a number"},
      {R"({"w": 32, "h": 24, "fl_x": 30, "frames": []})", "empty 'frames'"},
      {R"({"w": 32, "h": 24, "fl_x": 30, "frames": [{"transform_matrix": "identity"}]})", "4x4"},
      {R"({"fl_x": 30, "frames": [{"transform_matrix": )" + pose + "}]}", "'w' or 'h'"},
      {R"({"render_width": 32, "render_height": 24, "camera_path": [{"camera_to_world": )" + flat + R"(, "fov": 0}]})", "'fov'"},
      {R"({"render_width": 32, "render_height": 24, "camera_path": [{"camera_to_world": )" + flat + R"(, "fov": 50, "aspect": -1}]})",
       "'aspect' -1 is not positive"},
      {R"({"w": 32, "h": 24, "fl_x": 30, "camera_model": "OPENCV_FISHEYE", "frames": [{"transform_matrix": )" + pose + "}]}",
       "a fisheye camera is not read here"},
      {R"({"w": 32, "h": 24, "fl_x": 30, "frames": [{"k3": 0.02, "transform_matrix": )" + pose + "}]}", "'k3' is not zero"},
      {R"({"render_width": 32, "render_height": 24, "camera_path": []})", "'camera_path'"},
      {R"({"render_width": 32, "camera_path": [{"camera_to_world": )" + flat + R"(, "fov": 50}]})", "render_height"},
      {R"({"something": 1})", "not a camera file"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    SCOPED_TRACE(cases[i].first);
    const fs::path file = f.dir / ("bad_" + std::to_string(i) + ".json");
    WriteFileAtomic(file, cases[i].first);
    RenderStageOptions r;
    r.workspace = f.ws;
    r.cameras = file.string();
    testing::ExpectError([&] { RenderStage(r); }, cases[i].second);
    testing::ExpectError([&] { RenderStage(r); }, file.string());
    EXPECT_EQ(testing::Snapshot(ws.root()), before);
  }
  RenderStageOptions framed;
  framed.workspace = f.ws;
  framed.frames = "0:2";
  testing::ExpectError([&] { framed.Check(); }, "give --cameras too");
  framed.cameras = "x.json";
  framed.frames = "0:2:0";
  testing::ExpectError([&] { framed.Check(); }, "STEP must be at least 1");
  RenderStageOptions r;
  r.workspace = f.ws;
  r.cameras = "x.json";
  r.cameras_name = "views";
  testing::ExpectError([&] { r.Check(); }, "render stage's own outputs");
  r.cameras_name = "../elsewhere";
  testing::ExpectError([&] { r.Check(); }, "plain folder name");
}

}  // namespace
}  // namespace sparsenvs

namespace sparsenvs {
namespace {

// Depth as data: npy and pfm hold the same float render, png16 the same to half its stated unit,
// the photos' units are the workspace's divided by normalize's scale, and each point of the point cloud lies on
// its pixel's ray at its pixel's depth (in the photos' frame too, through the recorded similarity).
TEST(RenderDepthTest, DepthFilesAndPointCloudsHoldTheRenderedDepth) {
  Fixture f;
  Infer({f.ws, f.ckpt, 32});
  const Workspace ws(f.ws);
  RenderStageOptions r;
  r.workspace = f.ws;
  r.path_frames = 0;
  r.depth_units = "photos";
  r.point_cloud = true;
  fs::remove(ws.NormalizationPath());
  testing::ExpectError([&] { RenderStage(r); }, "normalization.json: missing");
  EXPECT_FALSE(fs::exists(ws.RendersDir()));
  // A similarity as normalize records it: x_scene = s * R * (x_sfm - c).
  const double s = 2.5;
  const Eigen::Matrix3d rot = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::Vector3d c(0.4, -1.0, 2.0);
  Eigen::Matrix4d scene_from_sfm = Eigen::Matrix4d::Identity();
  scene_from_sfm.topLeftCorner<3, 3>() = s * rot;
  scene_from_sfm.topRightCorner<3, 1>() = -s * rot * c;
  json matrix = json::array();
  for (int i = 0; i < 4; ++i) matrix.push_back({scene_from_sfm(i, 0), scene_from_sfm(i, 1), scene_from_sfm(i, 2), scene_from_sfm(i, 3)});
  WriteFileAtomic(ws.NormalizationPath(), json{{"scene_from_colmap", matrix}, {"scale", s}}.dump());

  const auto render = [&](const std::string& format, const std::string& units) {
    r.depth_format = format;
    r.depth_units = units;
    RenderStage(r);
    return json::parse(ReadFile(renders_layout::Stills(ws.RendersDir())))["views"][0];
  };
  const json npy = render("npy", "workspace");
  const std::string stem = fs::path(npy["view"].get<std::string>()).stem().string();
  const fs::path views = renders_layout::Views(ws.RendersDir());
  const cv::Mat depth = ReadDepthFile(views / (stem + "_depth.npy"));
  const PointCloud cloud = ReadPly(views / (stem + ".ply"));
  EXPECT_EQ(render("pfm", "workspace")["depth_file"], stem + "_depth.pfm");
  EXPECT_EQ(cv::norm(ReadDepthFile(views / (stem + "_depth.pfm")), depth, cv::NORM_INF), 0);
  const json png16 = render("png16", "workspace");
  const double unit = png16["depth_units_per_count"];
  EXPECT_LE(cv::norm(ReadDepthFile(views / (stem + "_depth16.png"), unit), depth, cv::NORM_INF), 0.5 * unit * 1.0001);
  render("npy", "photos");
  const cv::Mat sfm_depth = ReadDepthFile(views / (stem + "_depth.npy"));
  EXPECT_LE(cv::norm(sfm_depth * s - depth, cv::NORM_INF), 1e-6 * cv::norm(depth, cv::NORM_INF));
  const PointCloud sfm_cloud = ReadPly(views / (stem + ".ply"));

  // Each point back on its pixel: the render's camera is the view's at the depth map's size.
  const Scene scene = ReadSceneJson(ws.CamerasPath());
  const SceneView* view = nullptr;
  for (const SceneView& v : scene.views)
    if (fs::path(v.name).stem() == stem) view = &v;
  ASSERT_NE(view, nullptr);
  Camera camera = view->camera.Scaled(depth.cols, depth.rows);
  ASSERT_GT(cloud.points.size(), 0u);
  ASSERT_EQ(sfm_cloud.points.size(), cloud.points.size());
  size_t matched = 0;
  for (size_t i = 0; i < cloud.points.size(); ++i) {
    const Eigen::Vector3d from_scene = cloud.points[i].cast<double>();
    const Eigen::Vector3d from_sfm = (scene_from_sfm * sfm_cloud.points[i].cast<double>().homogeneous()).head<3>();
    for (const Eigen::Vector3d& x : {from_scene, from_sfm}) {
      const Eigen::Vector3d in_cam = view->cam_from_world * x;
      const Eigen::Vector2d pixel(camera.fx * in_cam.x() / in_cam.z() + camera.cx, camera.fy * in_cam.y() / in_cam.z() + camera.cy);
      const int col = static_cast<int>(std::floor(pixel.x())), row = static_cast<int>(std::floor(pixel.y()));
      ASSERT_TRUE(col >= 0 && col < depth.cols && row >= 0 && row < depth.rows) << pixel.transpose();
      EXPECT_NEAR(pixel.x(), col + 0.5, 1e-3);
      EXPECT_NEAR(pixel.y(), row + 0.5, 1e-3);
      EXPECT_NEAR(in_cam.z(), depth.at<float>(row, col), 1e-5 * depth.at<float>(row, col));
    }
    ++matched;
  }
  EXPECT_EQ(matched, cloud.points.size());
}

}  // namespace
}  // namespace sparsenvs
