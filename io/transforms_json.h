#pragma once
// Blender NeRF-synthetic transforms_{train,val,test}.json and instant-ngp / nerfstudio
// transforms.json. Both store camera-to-world matrices in OpenGL camera axes (x right, y up, z back).
#include <cstdint>
#include <filesystem>
#include <nlohmann/json_fwd.hpp>
#include <string>

#include "io/image_io.h"
#include "io/scene.h"

namespace sparsenvs {

// Reads transforms_train.json (required), transforms_val.json and transforms_test.json (if present).
// View names are "<split>_<file stem>.png"; cameras from camera_angle_x at the images' stored size;
// the working camera is scaled to `resolution` x `resolution`*aspect; near 2, far 6 (docs/design.md §2).
Scene LoadBlenderScene(const std::filesystem::path& dir, int resolution, ImageCheck check = ImageCheck::kDecode);

// What LoadTransformsScene does with a frame whose image is not in the folder: skip it with a notice
// giving the count (as instant-ngp trains on the frames it finds), or refuse the file.
enum class MissingImages { kSkip, kRefuse };
// What LoadTransformsScene does with a fisheye frame (camera_model OPENCV_FISHEYE, or instant-ngp's
// is_fisheye; k1..k4 of OpenCV's fisheye model): refuse it, or read it as SceneView::fisheye for
// the caller to undistort its image (import-transforms does).
enum class FisheyeLens { kRefuse, kUndistort };
// Reads an instant-ngp transforms.json: intrinsics from fl_x/fl_y (or camera_angle_x/_y), cx, cy,
// w, h, k1, k2, p1, p2 at the top level, each overridable per frame; file paths written with '\'
// as well as '/'. A frame whose image is smaller than w x h (a shrunk copy) gets its camera scaled to
// the actual size. A camera_model other than a pinhole with those four terms (EQUIRECTANGULAR, and a
// fisheye unless `fisheye` says to undistort it) and non-zero k3..k6 on a pinhole are refused.
// Bounds come from SetBoundsFromCameraGeometry: the format has none. Every 8th frame (in file-name
// order) is a test view.
Scene LoadTransformsScene(const std::filesystem::path& file, ImageCheck check = ImageCheck::kDecode,
                          MissingImages missing = MissingImages::kSkip, FisheyeLens fisheye = FisheyeLens::kRefuse);

// instant-ngp / nerfstudio transforms.json for `scene`, with per-frame intrinsics, file paths given
// as image_prefix + view name (relative to the JSON's folder).
nlohmann::json TransformsJsonFromScene(const Scene& scene, const std::string& image_prefix);

// One camera to render, from a camera file.
struct CameraFrame {
  std::string name;       // "0000", "0001", ... in the file's order
  Camera camera;          // at the size the file gives
  Rigid3 cam_from_world;  // OpenCV axes, in the frame of the file (for `render`: the workspace's)
  double near = 0, far = 0;  // the file's bounds (transforms.json frames as `export` writes them); 0: none
};

// Cameras from (a) an instant-ngp / nerfstudio transforms.json ("frames" with transform_matrix;
// intrinsics per frame or shared, as LoadTransformsScene, but w and h required, no images read; a
// file with nerfstudio's applied_transform, as `export --format transforms` writes, has its poses
// taken back through it into the world they came from),
// (b) a nerfstudio camera_path.json ("camera_path" entries with camera_to_world as 16 numbers
// row-major or 4x4, fov the vertical field of view in degrees; render_width and render_height; an
// entry's aspect that differs from theirs, as the viewer writes its window's, is left out with a
// notice, as nerfstudio's renderer leaves it out), or (c) our own cameras.json (every view). Throws
// sparsenvs::Error naming the file and the field for NaN, a matrix that is not a rotation, a focal or
// fov that is not positive, a size above max_side pixels, a known field of the wrong type, or no frames.
std::vector<CameraFrame> ReadCameraFile(const std::filesystem::path& file, int max_side = 16384);

// The frames a range "A:B[:STEP]" picks, as a Python slice does: from A (default 0) up to B
// (excluded; default the last), every STEP-th (default 1); each frame keeps its name (its index in
// the file). Empty `range`: all. Throws sparsenvs::Error naming `origin` for a range that is not of
// that form or picks no frame.
std::vector<CameraFrame> SelectFrames(const std::vector<CameraFrame>& frames, const std::string& range, const std::string& origin);
// The range's parts (end: INT64_MAX when not given); throws sparsenvs::Error for a range not of that form.
struct FrameRange {
  int64_t begin = 0, end = INT64_MAX, step = 1;
};
FrameRange ParseFrameRange(const std::string& range);

}  // namespace sparsenvs
