// LLFF, Blender and instant-ngp scene files: conventions, round trips and the rejection of bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

using testing::ExpectError;

TEST(LlffTest, SceneToInternalAndBackIsBitExact) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir.path(), 9, 400, 300, 4);
  const Scene scene = LoadLlffScene(dir.path(), 4);
  ASSERT_EQ(scene.views.size(), 9u);
  EXPECT_EQ(scene.kind, SceneKind::kForwardFacing);
  EXPECT_EQ(scene.views[0].split, "test");  // every 8th: 0 and 8
  EXPECT_EQ(scene.views[8].split, "test");
  EXPECT_EQ(scene.views[1].split, "train");
  // Working camera: hwf 400 x 300, focal 360, images 100 x 75 -> focal 90, centred.
  EXPECT_EQ(scene.views[3].camera.width, 100);
  EXPECT_DOUBLE_EQ(scene.views[3].camera.fx, 90);
  EXPECT_DOUBLE_EQ(scene.views[3].camera.cy, 37.5);
  EXPECT_EQ(SerializeNpy(NpyFromPosesBounds(PosesBoundsFromScene(scene))), ReadFile(dir / "poses_bounds.npy"));
}

TEST(LlffTest, SceneJsonRoundTripIsExact) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir.path(), 3, 64, 48, 1);
  const Scene scene = LoadLlffScene(dir.path(), 1);
  WriteSceneJson(scene, dir / "cameras.json");
  const Scene back = ReadSceneJson(dir / "cameras.json");
  EXPECT_EQ(SerializeNpy(NpyFromPosesBounds(PosesBoundsFromScene(back))), ReadFile(dir / "poses_bounds.npy"));
  EXPECT_EQ(back.views[1].camera.fx, scene.views[1].camera.fx);
  EXPECT_FALSE(back.background);  // photos: nothing is transparent
  Scene grey = scene;
  grey.background = std::array<float, 3>{0.25f, 0.5f, 1.f};
  WriteSceneJson(grey, dir / "grey.json");
  EXPECT_EQ(ReadSceneJson(dir / "grey.json").background, grey.background);
}

TEST(SceneJsonTest, RejectsMalformedAndIncompleteFiles) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir.path(), 2, 64, 48, 1);
  WriteSceneJson(LoadLlffScene(dir.path(), 1), dir / "cameras.json");
  const json good = json::parse(ReadFile(dir / "cameras.json"));
  auto with = [&](const json& j, const std::string& mention) {
    testing::WriteBytes(dir / "cameras.json", j.dump());
    ExpectError([&] { ReadSceneJson(dir / "cameras.json"); }, mention);
  };
  testing::WriteBytes(dir / "cameras.json", good.dump().substr(0, 100));
  ExpectError([&] { ReadSceneJson(dir / "cameras.json"); }, "malformed JSON");
  json j = good;
  j["version"] = 2;
  with(j, "version 2");
  j = good;
  j["views"][1].erase("near");
  with(j, "views[1]: missing field 'near'");
  j = good;
  j["views"][0]["camera"]["fx"] = "big";
  with(j, "wrong type");
  // A size beyond an int (found by the camera_file fuzzer): converting it was undefined behaviour.
  for (const json& width : {json(5.5e96), json(4294967296LL), json(-1e300), json(1008.5)}) {
    j = good;
    j["views"][0]["camera"]["width"] = width;
    with(j, "field 'width' has the wrong type");
  }
  j = good;
  j["views"][0]["camera"]["width"] = 64.0;  // a whole number written with a fraction is read
  testing::WriteBytes(dir / "cameras.json", j.dump());
  EXPECT_EQ(ReadSceneJson(dir / "cameras.json").views[0].camera.width, 64);
  j = good;
  j["views"][0]["cam_from_world"]["rotation"][0][0] = 5.0;
  with(j, "not a rotation");
  j = good;
  j["views"][1]["name"] = j["views"][0]["name"];
  with(j, "appears twice");
  j = good;
  j["views"][0]["far"] = 0.5;
  with(j, "not 0 < near < far");
  j = good;
  j["background"] = {1.0, 2.0, 0.0};
  with(j, "'background' must be three values in [0, 1]");
  j["background"] = {1.0, 1.0};
  with(j, "background");
}

TEST(LlffTest, RejectsBadPosesBounds) {
  testing::TempDir dir;
  const auto rows = testing::WriteSyntheticLlffScene(dir.path(), 2, 64, 48, 1);
  auto write = [&](std::vector<std::vector<double>> r, int cols = 17) {
    NpyArray a;
    a.shape = {static_cast<int64_t>(r.size()), cols};
    for (auto& row : r) a.data.insert(a.data.end(), row.begin(), row.begin() + cols);
    WriteNpy(dir / "poses_bounds.npy", a);
  };
  const fs::path file = dir / "poses_bounds.npy";
  write(rows, 15);
  ExpectError([&] { ReadPosesBounds(file); }, "(2, 15)");
  auto bad = rows;
  bad[1][3] = std::nan("");
  write(bad);
  ExpectError([&] { ReadPosesBounds(file); }, "row 1 has NaN");
  bad = rows;
  bad[0][9] = 63.5;  // W
  write(bad);
  ExpectError([&] { ReadPosesBounds(file); }, "not a positive integer");
  bad = rows;
  std::swap(bad[0][15], bad[0][16]);  // near > far
  write(bad);
  ExpectError([&] { ReadPosesBounds(file); }, "near");
  bad = rows;
  bad[0][0] *= 2;  // not orthonormal
  write(bad);
  ExpectError([&] { ReadPosesBounds(file); }, "orthonormal");
  bad = rows;
  for (int k : {0, 5, 10}) bad[0][k] = -bad[0][k];  // reflection: flip the "down" column
  write(bad);
  ExpectError([&] { ReadPosesBounds(file); }, "reflection");
  write(rows);
  fs::remove(dir / "images" / "img_001.png");
  ExpectError([&] { LoadLlffScene(dir.path(), 1); }, "holds 1 images but poses_bounds.npy has 2 rows");
  ExpectError([&] { LoadLlffScene(dir.path(), 8); }, "images_8");
}

// A Blender scene: two square RGBA images and transforms_{train,test}.json.
fs::path WriteBlenderScene(const testing::TempDir& dir) {
  const double angle = 2 * std::atan(0.5);  // focal = width
  fs::create_directories(dir / "train");
  fs::create_directories(dir / "test");
  cv::Mat bgra(80, 80, CV_8UC4, cv::Scalar(0, 0, 255, 255));
  cv::imwrite((dir / "train" / "r_0.png").string(), bgra);
  cv::imwrite((dir / "test" / "r_0.png").string(), bgra);
  // A camera 4 units along +z looking at the origin (OpenGL: looks down its -z).
  json identity_at_4 = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 4}, {0, 0, 0, 1}};
  testing::WriteBytes(dir / "transforms_train.json",
                      json{{"camera_angle_x", angle}, {"frames", {{{"file_path", "./train/r_0"}, {"transform_matrix", identity_at_4}}}}}.dump());
  testing::WriteBytes(dir / "transforms_test.json",
                      json{{"camera_angle_x", angle}, {"frames", {{{"file_path", "./test/r_0"}, {"transform_matrix", identity_at_4}}}}}.dump());
  return dir.path();
}

TEST(BlenderTest, LoadsCamerasThatSeeTheOrigin) {
  testing::TempDir dir;
  const Scene scene = LoadBlenderScene(WriteBlenderScene(dir), 40);
  ASSERT_EQ(scene.views.size(), 2u);
  EXPECT_EQ(scene.kind, SceneKind::kObject);
  EXPECT_EQ(scene.background, (std::array<float, 3>{1, 1, 1}));  // what the RGBA images are composited over
  const SceneView& v = scene.views[0];
  EXPECT_EQ(v.name, "train_r_0.png");
  EXPECT_EQ(scene.views[1].split, "test");
  EXPECT_EQ(v.camera.width, 40);
  EXPECT_NEAR(v.camera.fx, 40, 1e-9);
  EXPECT_NEAR(v.source_camera.fx, 80, 1e-9);
  EXPECT_EQ(v.near, 2);
  EXPECT_EQ(v.far, 6);
  const Eigen::Vector3d origin_in_cam = v.cam_from_world * Eigen::Vector3d::Zero();
  EXPECT_NEAR(origin_in_cam.z(), 4, 1e-12);
  EXPECT_TRUE(v.camera.Project(origin_in_cam).isApprox(Eigen::Vector2d(20, 20)));
}

TEST(BlenderTest, RejectsMalformedFiles) {
  testing::TempDir dir;
  WriteBlenderScene(dir);
  const fs::path file = dir / "transforms_train.json";
  const std::string good = ReadFile(file);
  json j = json::parse(good);
  auto with = [&](const std::string& text, const std::string& mention) {
    testing::WriteBytes(file, text);
    ExpectError([&] { LoadBlenderScene(dir.path(), 40); }, mention);
  };
  with(good.substr(0, good.size() / 2), "malformed JSON");
  with("{\"camera_angle_x\": NaN, \"frames\": []}", "malformed JSON");
  json k = j;
  k.erase("camera_angle_x");
  with(k.dump(), "camera_angle_x");
  k = j;
  k["frames"] = json::array();
  with(k.dump(), "frames");
  k = j;
  k["frames"][0].erase("transform_matrix");
  with(k.dump(), "transform_matrix");
  k = j;
  k["frames"][0]["transform_matrix"][0][0] = 3.0;
  with(k.dump(), "not a rigid");
  k = j;
  k["frames"][0]["transform_matrix"][1] = {0, 1, 0};
  with(k.dump(), "row 1");
  k = j;
  k["frames"][0]["file_path"] = "./train/missing";
  with(k.dump(), "missing");
  k = j;
  k["camera_angle_x"] = "wide";
  with(k.dump(), "not a number");
  testing::WriteBytes(file, good);  // restored: loads again
  EXPECT_EQ(LoadBlenderScene(dir.path(), 40).views.size(), 2u);
}

TEST(TransformsTest, ReadsInstantNgpIntrinsicsAndScalesShrunkImages) {
  testing::TempDir dir;
  fs::create_directories(dir / "images");
  std::vector<json> frames;
  for (int i = 0; i < 10; ++i) {
    const std::string name = "images/" + std::to_string(1000 + i) + ".jpg";
    cv::imwrite((dir / name).string(), cv::Mat(48, 64, CV_8UC3, cv::Scalar(i, i, i)));
    // Cameras on a circle of radius 3 around the origin, looking at it (OpenGL axes).
    const double a = i * 2 * M_PI / 10;
    const Eigen::Vector3d c(3 * std::cos(a), 3 * std::sin(a), 0.5);
    const Eigen::Vector3d back = c.normalized();
    const Eigen::Vector3d right = Eigen::Vector3d::UnitZ().cross(back).normalized();
    const Eigen::Vector3d up = back.cross(right);
    json m = {{right.x(), up.x(), back.x(), c.x()}, {right.y(), up.y(), back.y(), c.y()}, {right.z(), up.z(), back.z(), c.z()}, {0, 0, 0, 1}};
    frames.push_back({{"file_path", name}, {"transform_matrix", m}});
  }
  frames[2]["fl_x"] = 130.0;  // a per-frame override
  json j = {{"fl_x", 120.0}, {"fl_y", 121.0}, {"cx", 63.0}, {"cy", 49.0}, {"w", 128}, {"h", 96}, {"k1", 0.01}, {"frames", frames}};
  testing::WriteBytes(dir / "transforms.json", j.dump());
  const Scene scene = LoadTransformsScene(dir / "transforms.json");
  ASSERT_EQ(scene.views.size(), 10u);
  EXPECT_EQ(scene.kind, SceneKind::kObject);
  const SceneView& v = scene.views[0];
  EXPECT_EQ(v.camera.width, 64);           // images are half of w x h
  EXPECT_DOUBLE_EQ(v.camera.fx, 60);
  EXPECT_DOUBLE_EQ(v.camera.fy, 60.5);
  EXPECT_DOUBLE_EQ(v.camera.cx, 31.5);
  EXPECT_EQ(v.camera.distortion[0], 0.01);
  EXPECT_DOUBLE_EQ(scene.views[2].camera.fx, 65);
  // Bounds from the geometry: the axes meet at the origin, 3.04 away.
  EXPECT_NEAR(v.near, 0.1 * std::hypot(3.0, 0.5), 1e-6);
  EXPECT_NEAR(v.far, 2.5 * std::hypot(3.0, 0.5), 1e-6);
  // Round trip through the writer keeps the cameras.
  testing::WriteBytes(dir / "out.json", TransformsJsonFromScene(scene, "images/").dump());
  const Scene again = LoadTransformsScene(dir / "out.json");
  EXPECT_TRUE(again.views[4].cam_from_world.rotation.isApprox(scene.views[4].cam_from_world.rotation, 1e-12));
  EXPECT_DOUBLE_EQ(again.views[2].camera.fx, 65);

  // A frame whose image is missing is skipped, as instant-ngp skips it (or refused when asked);
  // paths written with '\\' are read.
  j["frames"][3]["file_path"] = "images/nope.jpg";
  j["frames"][4]["file_path"] = "images\\1004.jpg";
  testing::WriteBytes(dir / "transforms.json", j.dump());
  ::testing::internal::CaptureStderr();
  const Scene skipped = LoadTransformsScene(dir / "transforms.json");
  const std::string notice = ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(skipped.views.size(), 9u);
  EXPECT_NE(notice.find("skipped 1 of 10 frames whose image is missing (the first: images/nope.jpg)"), std::string::npos) << notice;
  EXPECT_TRUE(std::any_of(skipped.views.begin(), skipped.views.end(), [](const SceneView& view) { return view.name == "1004.jpg"; }));
  ExpectError([&] { LoadTransformsScene(dir / "transforms.json", ImageCheck::kDecode, MissingImages::kRefuse); }, "frames[3]");
  // A path the system cannot look up (a name longer than any file system allows) is a missing
  // image too, not a filesystem_error out of the reader (a fuzzer finding).
  j["frames"][3]["file_path"] = "images/" + std::string(5000, 'n') + ".jpg";
  testing::WriteBytes(dir / "transforms.json", j.dump());
  ::testing::internal::CaptureStderr();
  EXPECT_EQ(LoadTransformsScene(dir / "transforms.json").views.size(), 9u);
  ::testing::internal::GetCapturedStderr();
  ExpectError([&] { LoadTransformsScene(dir / "transforms.json", ImageCheck::kDecode, MissingImages::kRefuse); }, "not found");
  j["frames"][3]["file_path"] = "images/1003.jpg";
  // Lenses the workspace does not model are refused, not read as a pinhole; a fisheye only where
  // the caller undistorts it (import-transforms).
  for (const auto& [key, value, message] : std::vector<std::tuple<std::string, json, std::string>>{
           {"camera_model", "OPENCV_FISHEYE", "a fisheye camera is not read here"},
           {"camera_model", "EQUIRECTANGULAR", "camera_model 'EQUIRECTANGULAR' is not read"},
           {"is_fisheye", true, "a fisheye camera is not read here"},
           {"is_fisheye", "yes", "'is_fisheye' is not true or false"},
           {"k3", 0.01, "'k3' is not zero"},
           {"k4", -0.2, "'k4' is not zero"}}) {
    json lens = j;
    lens[key] = value;
    testing::WriteBytes(dir / "transforms.json", lens.dump());
    ExpectError([&] { LoadTransformsScene(dir / "transforms.json"); }, message);
  }
  // Read for undistortion: k1..k4 are the fisheye's, the camera a pinhole without distortion, and
  // the image is named as the PNG that import writes. Both spellings of the lens mean the same.
  for (const auto& [key, value] : std::vector<std::pair<std::string, json>>{{"camera_model", "OPENCV_FISHEYE"}, {"is_fisheye", true}}) {
    json lens = j;
    lens[key] = value;
    lens["k1"] = 0.1, lens["k2"] = -0.02, lens["k3"] = 0.003, lens["k4"] = -0.0004;
    testing::WriteBytes(dir / "transforms.json", lens.dump());
    const Scene fisheye = LoadTransformsScene(dir / "transforms.json", ImageCheck::kDecode, MissingImages::kRefuse, FisheyeLens::kUndistort);
    ASSERT_EQ(fisheye.views.size(), 10u) << key;
    const SceneView& v = fisheye.views[0];
    ASSERT_TRUE(v.fisheye.has_value()) << key;
    EXPECT_EQ(*v.fisheye, (std::array<double, 4>{0.1, -0.02, 0.003, -0.0004})) << key;
    EXPECT_EQ(v.camera.distortion, (std::array<double, 4>{0, 0, 0, 0})) << key;
    EXPECT_EQ(v.name, "1000.png") << key;
    lens["p1"] = 0.001;  // OpenCV's fisheye has no tangential terms: not dropped, refused
    testing::WriteBytes(dir / "transforms.json", lens.dump());
    ExpectError([&] { LoadTransformsScene(dir / "transforms.json", ImageCheck::kDecode, MissingImages::kRefuse, FisheyeLens::kUndistort); },
                "'p1' is not zero: a fisheye lens has no tangential terms");
  }
  json pinhole = j;
  pinhole["camera_model"] = "OPENCV";
  pinhole["k3"] = 0.0;
  testing::WriteBytes(dir / "transforms.json", pinhole.dump());
  EXPECT_EQ(LoadTransformsScene(dir / "transforms.json").views.size(), 10u);
  j["w"] = 100;  // aspect no longer matches the images
  testing::WriteBytes(dir / "transforms.json", j.dump());
  ExpectError([&] { LoadTransformsScene(dir / "transforms.json"); }, "describes 100x96");
  j["w"] = 128;
  j.erase("fl_x");
  testing::WriteBytes(dir / "transforms.json", j.dump());
  ExpectError([&] { LoadTransformsScene(dir / "transforms.json"); }, "no focal length");
}

// nerfstudio's viewer writes its window's aspect beside render_width / render_height; its
// renderer ignores it: the frames keep the render size, the focal from fov and render_height.
TEST(CameraFileTest, AViewersAspectIsLeftOutAsNerfstudioLeavesIt) {
  testing::TempDir dir;
  const json entry = {{"camera_to_world", {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 4, 0, 0, 0, 1}}, {"fov", 50}, {"aspect", 1.66997}};
  const json path = {{"render_width", 1920}, {"render_height", 1080}, {"camera_path", {entry, entry}}};
  testing::WriteBytes(dir / "camera_path.json", path.dump());
  ::testing::internal::CaptureStderr();
  const std::vector<CameraFrame> frames = ReadCameraFile(dir / "camera_path.json");
  const std::string notice = ::testing::internal::GetCapturedStderr();
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[1].camera.width, 1920);
  EXPECT_EQ(frames[1].camera.height, 1080);
  EXPECT_DOUBLE_EQ(frames[1].camera.fy, 540 / std::tan(25 * M_PI / 180));
  EXPECT_DOUBLE_EQ(frames[1].camera.fx, frames[1].camera.fy);
  EXPECT_NE(notice.find("'aspect' 1.66997 differs"), std::string::npos) << notice;
  EXPECT_EQ(notice.find("camera_path[1]"), std::string::npos) << "one notice per file: " << notice;
}

// --frames picks part of a path as a Python slice picks part of a list.
TEST(CameraFileTest, AFrameRangeIsASliceOfTheFileKeepingEachFramesName) {
  std::vector<CameraFrame> frames(10);
  for (int i = 0; i < 10; ++i) frames[i].name = std::to_string(i);
  auto names = [&](const std::string& range) {
    std::string out;
    for (const CameraFrame& f : SelectFrames(frames, range, "path.json")) out += f.name;
    return out;
  };
  EXPECT_EQ(names(""), "0123456789");
  EXPECT_EQ(names("2:8:3"), "25");
  EXPECT_EQ(names(":3"), "012");
  EXPECT_EQ(names("7:"), "789");
  EXPECT_EQ(names("::4"), "048");
  EXPECT_EQ(names("8:100"), "89");
  for (const auto& [range, message] : std::vector<std::pair<std::string, std::string>>{
           {"3", "give A:B or A:B:STEP"}, {"1:2:3:4", "give A:B or A:B:STEP"}, {"a:5", "'a' is not a whole number"},
           {"-1:5", "'-1' is not a whole number"}, {"1:5:0", "STEP must be at least 1"}, {"20:30", "path.json: --frames 20:30 picks none of its 10"},
           {"5:5", "picks none"}})
    ExpectError([&] { SelectFrames(frames, range, "path.json"); }, message);
}

}  // namespace
}  // namespace sparsenvs
