#include "pipeline/sfm/import.h"

#include <algorithm>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/digest.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "pipeline/common/stage.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;
namespace {

enum class ImageCopy { kBytes, kDecodeToPng };

json ViewsJson(const Scene& scene) {
  json views = {{"train", json::array()}, {"val", json::array()}, {"test", json::array()}};
  for (const SceneView& v : scene.views) views[v.split].push_back(v.name);
  return views;
}

json IdentityNormalization(const std::string& why) {
  return {{"format", "sparsenvs-normalization"}, {"version", 1},
          {"scene_from_source", {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}}},
          {"scale", 1.0}, {"note", why}};
}

// The photo taken through OpenCV's fisheye model with k1..k4, resampled (bilinear) to the pinhole
// `camera`: each pinhole pixel looks up where its ray meets the fisheye image. What falls outside the
// photo is black.
cv::Mat UndistortFisheye(const cv::Mat& rgb, const Camera& camera, const std::array<double, 4>& k) {
  const cv::Matx33d K(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  cv::Mat map_x, map_y, out;
  cv::fisheye::initUndistortRectifyMap(K, cv::Vec4d(k[0], k[1], k[2], k[3]), cv::Matx33d::eye(), K, cv::Size(camera.width, camera.height),
                                       CV_32FC1, map_x, map_y);
  cv::remap(rgb, out, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
  return out;
}

// Writes images/ and scene/ for an imported scene. Everything is staged in sibling folders first
// and swapped in by renames, so a failure leaves the workspace as it was.
void WriteImportedScene(const Workspace& ws, const Scene& scene, ImageCopy copy, const std::string& stage,
                        const json& params, const std::map<std::string, std::string>& inputs, const StageTimer& timer) {
  fs::create_directories(ws.root());
  StagedDirectory images(ws.ImagesDir()), scene_dir(ws.SceneDir());
  for (const SceneView& view : scene.views) {
    if (view.fisheye) {
      // The reader scaled the camera to this image's upright size, so the maps fit it.
      SaveImageRgb(images / view.name, UndistortFisheye(LoadImageRgb(view.source_image), view.camera, *view.fisheye));
    } else if (copy == ImageCopy::kBytes) {
      WriteFileAtomic(images / view.name, ReadFile(view.source_image));
    } else {
      const cv::Mat rgb = LoadImageRgb(view.source_image);
      SaveImageRgb(images / view.name, ResizeArea(rgb, view.camera.width, view.camera.height));
    }
  }
  WriteSceneJson(scene, scene_dir / ws.CamerasPath().filename());
  std::string message;
  try {
    WritePosesBounds(PosesBoundsFromScene(scene), scene_dir / ws.PosesBoundsPath().filename());
  } catch (const Error& e) {
    message = std::string("no poses_bounds.npy: ") + e.what();
  }
  WriteFileAtomic(scene_dir / ws.ViewsPath().filename(), ViewsJson(scene).dump(1) + "\n");
  WriteFileAtomic(scene_dir / ws.NormalizationPath().filename(),
                  IdentityNormalization("imported with known cameras: the scene keeps the source's frame").dump(1) + "\n");
  images.Commit();
  scene_dir.Commit();
  StageRecord record = DoneRecord(ws, params, inputs, {ws.ImagesDir(), ws.SceneDir()}, timer);
  record.message = message;
  ws.WriteStage(stage, record);
}

void CheckCommon(const std::string& input, const char* input_flag, const std::string& workspace) {
  if (input.empty()) throw Error(Msg() << "missing " << input_flag);
  if (workspace.empty()) throw Error("missing --workspace");
}

}  // namespace

void ImportLlffOptions::Check() const {
  CheckCommon(scene, "--scene", workspace);
  if (factor < 1 || factor > 64) throw Error(Msg() << "--factor must be between 1 and 64, got " << factor);
}

void ImportBlenderOptions::Check() const {
  CheckCommon(scene, "--scene", workspace);
  if (resolution < 8 || resolution > 8192) throw Error(Msg() << "--resolution must be between 8 and 8192, got " << resolution);
}

void ImportTransformsOptions::Check() const {
  CheckCommon(file, "--file", workspace);
  if ((near != 0 || far != 0) && !(near > 0 && far > near))
    throw Error(Msg() << "--near and --far must satisfy 0 < near < far, got " << near << " and " << far);
}

Scene ImportLlff(const ImportLlffOptions& options) {
  const StageStart start(options.workspace);
  const Workspace& ws = start.ws;
  const Scene scene = LoadLlffScene(options.scene, options.factor);
  const fs::path images = scene.views.front().source_image.parent_path();
  WriteImportedScene(ws, scene, ImageCopy::kBytes, StageName::kImport,
                     {{"format", "llff"}, {"scene", options.scene}, {"factor", options.factor}},
                     {{(fs::path(options.scene) / "poses_bounds.npy").string(), DigestFile(fs::path(options.scene) / "poses_bounds.npy")},
                      {images.string(), DigestDirectory(images)}},
                     start.timer);
  return scene;
}

Scene ImportBlender(const ImportBlenderOptions& options) {
  const StageStart start(options.workspace);
  const Workspace& ws = start.ws;
  const Scene scene = LoadBlenderScene(options.scene, options.resolution);
  std::map<std::string, std::string> inputs;
  for (const char* split : {"train", "val", "test"}) {
    const fs::path file = fs::path(options.scene) / (std::string("transforms_") + split + ".json");
    if (fs::exists(file)) inputs[file.string()] = DigestFile(file);
  }
  WriteImportedScene(ws, scene, ImageCopy::kDecodeToPng, StageName::kImport,
                     {{"format", "blender"}, {"scene", options.scene}, {"resolution", options.resolution}}, inputs, start.timer);
  return scene;
}

Scene ImportTransforms(const ImportTransformsOptions& options) {
  const StageStart start(options.workspace);
  const Workspace& ws = start.ws;
  Scene scene = LoadTransformsScene(options.file, ImageCheck::kDecode, options.require_images ? MissingImages::kRefuse : MissingImages::kSkip,
                                    FisheyeLens::kUndistort);
  const auto fisheye = std::count_if(scene.views.begin(), scene.views.end(), [](const SceneView& v) { return v.fisheye.has_value(); });
  if (fisheye > 0)
    std::fprintf(stderr,
                 "import-transforms: notice: %td fisheye photos (OpenCV's model, k1..k4) undistorted to pinhole images of the same focal "
                 "and centre, as PNG; what lies beyond their field of view is cut\n",
                 fisheye);
  if (options.near > 0)
    for (SceneView& v : scene.views) v.near = options.near, v.far = options.far;
  WriteImportedScene(ws, scene, ImageCopy::kBytes, StageName::kImport,
                     {{"format", "transforms"}, {"file", options.file}, {"near", options.near}, {"far", options.far}},
                     {{options.file, DigestFile(options.file)}}, start.timer);
  return scene;
}

}  // namespace sparsenvs
