#pragma once
// The scene every stage after import works on: named views with a camera, a pose and depth bounds.
// Stored in the workspace as scene/cameras.json (canonical) beside an LLFF poses_bounds.npy.
#include <array>
#include <filesystem>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <vector>

#include "io/camera.h"

namespace sparsenvs {

enum class SceneKind { kForwardFacing, kObject };  // spiral vs orbit paths, inverse-depth vs depth sampling

struct SceneView {
  std::string name;            // file name under the workspace's images/ folder
  std::filesystem::path source_image;  // where import found it (not stored in cameras.json)
  std::string split = "train"; // "train", "val" or "test"
  Camera camera;               // at the resolution of the image in images/
  // The camera at the resolution the poses were estimated at (LLFF's "hwf of the full-resolution
  // images"); equal to `camera` when the images were not resized.
  Camera source_camera;
  Rigid3 cam_from_world;
  double near = 0, far = 0;
  // A fisheye lens (OpenCV's model, k1..k4) that source_image was taken through; `camera` is then
  // the pinhole with the same focal and centre that import undistorts the image to. Set only where
  // the reader was asked to (LoadTransformsScene with FisheyeLens::kUndistort).
  std::optional<std::array<double, 4>> fisheye;
};

struct Scene {
  SceneKind kind = SceneKind::kForwardFacing;
  std::vector<SceneView> views;
  // The colour the images were composited over (RGB in [0, 1]; Blender scenes: white, under their
  // alpha): what a ray that leaves the scene sees. None for photos, which have no transparent pixels.
  std::optional<std::array<float, 3>> background;

  const SceneView* Find(const std::string& name) const;
  std::vector<const SceneView*> Split(const std::string& split) const;
};

const char* ToString(SceneKind kind);
// Forward-facing when every optical axis is within 50 degrees of the mean axis.
SceneKind ClassifySceneKind(const std::vector<SceneView>& views);
// Checks what every later stage relies on and throws sparsenvs::Error naming `origin` otherwise:
// at least one view, unique names, finite cameras and poses, proper rotations, 0 < near < far.
void ValidateScene(const Scene& scene, const std::string& origin);

nlohmann::json SceneToJson(const Scene& scene);
Scene SceneFromJson(const nlohmann::json& json, const std::string& origin);
Scene ReadSceneJson(const std::filesystem::path& path);
void WriteSceneJson(const Scene& scene, const std::filesystem::path& path);  // atomic

// Views with a near/far derived from nothing but camera geometry (no points, no depth): the point
// closest to all optical axes is taken as the scene centre at median distance D; near = 0.1 D,
// far = 2.5 D. Used where a format stores no bounds (instant-ngp).
void SetBoundsFromCameraGeometry(std::vector<SceneView>* views);

}  // namespace sparsenvs
