#include "pipeline/sfm/export.h"

#include <cmath>
#include <nlohmann/json.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "pipeline/common/stage.h"

namespace sparsenvs {
namespace fs = std::filesystem;
namespace {

bool SameIntrinsics(const Camera& a, const Camera& b) {
  return a.width == b.width && a.height == b.height && a.fx == b.fx && a.fy == b.fy && a.cx == b.cx && a.cy == b.cy &&
         a.distortion == b.distortion;
}

ColmapModel ColmapFromScene(const Scene& scene) {
  ColmapModel model;
  uint32_t image_id = 1;
  for (const SceneView& view : scene.views) {
    uint32_t camera_id = 0;
    for (const auto& [id, c] : model.cameras)
      if (SameIntrinsics(CameraFromColmap(c), view.camera)) camera_id = id;
    if (camera_id == 0) {
      camera_id = static_cast<uint32_t>(model.cameras.size() + 1);
      model.cameras[camera_id] = ColmapFromCamera(view.camera, camera_id);
    }
    ColmapImage image;
    image.image_id = image_id++;
    image.qvec = ColmapQvec(view.cam_from_world);
    image.tvec = view.cam_from_world.translation();
    image.camera_id = camera_id;
    image.name = view.name;
    model.images[image.image_id] = image;
  }
  return model;
}

void CopyImages(const Workspace& ws, const Scene& scene, const fs::path& dir) {
  fs::create_directories(dir);
  for (const SceneView& view : scene.views) WriteFileAtomic(dir / view.name, ReadFile(ws.ImagePath(view.name)));
}

}  // namespace

void ExportOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (format != "colmap-txt" && format != "colmap-bin" && format != "llff" && format != "transforms")
    throw Error(Msg() << "--format must be colmap-txt, colmap-bin, llff or transforms, got '" << format << "'");
}

std::string Export(const ExportOptions& options) {
  const StageTimer timer;
  const Workspace ws(options.workspace);
  ws.RequireScene();
  const Scene scene = ReadSceneJson(ws.CamerasPath());
  const fs::path out = options.out.empty() ? ws.ExportDir(options.format) : fs::path(options.out);
  // Stage beside the target, then swap it in: an export that fails leaves the previous one intact.
  StagedDirectory staged(out);
  if (options.format == "colmap-txt" || options.format == "colmap-bin") {
    const ColmapModel model = ColmapFromScene(scene);
    if (options.format == "colmap-txt") WriteColmapModelText(model, staged.path());
    else WriteColmapModelBinary(model, staged.path());
  } else if (options.format == "llff") {
    const std::vector<LlffRow> rows = PosesBoundsFromScene(scene);
    WritePosesBounds(rows, staged / "poses_bounds.npy");
    const SceneView& first = scene.views.front();
    const double ratio = static_cast<double>(first.source_camera.width) / first.camera.width;
    const int factor = static_cast<int>(std::lround(ratio));
    const bool integer = std::abs(ratio - factor) < 1e-9 && factor > 1;
    CopyImages(ws, scene, staged / (integer ? "images_" + std::to_string(factor) : std::string("images")));
  } else {
    const fs::path images_from_out = fs::relative(fs::absolute(ws.ImagesDir()), fs::absolute(out));
    WriteFileAtomic(staged / "transforms.json", TransformsJsonFromScene(scene, images_from_out.generic_string() + "/").dump(2) + "\n");
  }
  staged.Commit();
  if (options.out.empty()) ws.WriteStage("export-" + options.format, DoneRecord(ws, {{"format", options.format}}, {}, {out}, timer));
  return out.string();
}

}  // namespace sparsenvs
