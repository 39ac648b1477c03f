// render --cameras: the workspace's own cameras, exported and read back, render exactly the stills;
// nerfstudio's camera_path.json reads back to the same poses; bad camera files are refused, naming
// the field, with nothing written.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "io/atomic_file.h"
#include "io/scene.h"
#include "io/transforms_json.h"
#include "io/workspace.h"
#include "pipeline/sfm/export.h"
#include "tests/pipeline/nvs/workspace_fixture.h"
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
    char frame[16];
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
      {R"({"render_width": 32, "render_height": 24, "camera_path": [{"camera_to_world": )" + flat + R"(, "fov": 50, "aspect": 2}]})",
       "'aspect'"},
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
