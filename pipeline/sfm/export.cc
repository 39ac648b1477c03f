#include "pipeline/sfm/export.h"

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "io/depth_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "pipeline/common/stage.h"
#include "pipeline/sfm/normalize.h"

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

// The sfm model's points, moved into the scene's frame (normalize's similarity), and each exported
// image's keypoints with the points they see, so that the export can seed a dense or Gaussian
// reconstruction. An imported scene (no sfm model) has none.
void AddSfmPoints(const Workspace& ws, ColmapModel* model) {
  if (!fs::exists(ws.SparseDir() / "cameras.bin") && !fs::exists(ws.SparseDir() / "cameras.txt")) {
    std::fprintf(stderr, "export: notice: %s has no sfm model (an imported scene): the export has no points\n", ws.root().string().c_str());
    return;
  }
  const ColmapModel sfm = ReadColmapModel(ws.SparseDir());
  const Normalization n = ReadNormalization(ws);
  std::map<uint32_t, uint32_t> exported;  // sfm image id -> export image id, for the images of the same name and size
  for (auto& [id, image] : model->images)
    for (const auto& [sfm_id, sfm_image] : sfm.images) {
      const ColmapCamera& a = model->cameras.at(image.camera_id), &b = sfm.cameras.at(sfm_image.camera_id);
      if (sfm_image.name != image.name || a.width != b.width || a.height != b.height) continue;
      image.points2d = sfm_image.points2d;
      image.point3d_ids = sfm_image.point3d_ids;
      exported[sfm_id] = id;
    }
  for (const auto& [point_id, point] : sfm.points3d) {
    ColmapPoint3D p = point;
    p.xyz = (n.scene_from_photos * point.xyz.homogeneous()).head<3>();
    p.track.clear();
    for (const ColmapTrackElement& t : point.track)
      if (exported.count(t.image_id)) p.track.push_back({exported.at(t.image_id), t.point2d_idx});
    if (!p.track.empty()) model->points3d[point_id] = p;
  }
  // A keypoint whose point was left out (seen only by images not exported) has none.
  for (auto& [id, image] : model->images)
    for (uint64_t& point_id : image.point3d_ids)
      if (point_id != kInvalidPoint3DId && !model->points3d.count(point_id)) point_id = kInvalidPoint3DId;
}

// The rotation of the world that brings the cameras' mean up (OpenCV -y) to +z, the up axis of
// nerfstudio's and instant-ngp's worlds, so that a viewer opens upright. A mean up within 15 degrees
// of a world axis is snapped to it: a world that is upright already (Blender's, instant-ngp's) is
// kept, and the workspace's recentred LLFF world (y down) becomes (x, z, -y), as nerfstudio turns
// COLMAP's.
Eigen::Matrix3d UprightRotation(const Scene& scene) {
  Eigen::Vector3d up = Eigen::Vector3d::Zero();
  for (const SceneView& v : scene.views) up -= v.cam_from_world.rotation.row(1).transpose();
  if (up.norm() < 1e-9) return Eigen::Matrix3d::Identity();
  up.normalize();
  Eigen::Index axis = 0;
  up.cwiseAbs().maxCoeff(&axis);
  if (std::abs(up[axis]) > std::cos(15 * M_PI / 180)) up = Eigen::Vector3d::Unit(axis) * (up[axis] > 0 ? 1 : -1);
  return Eigen::Quaterniond::FromTwoVectors(up, Eigen::Vector3d::UnitZ()).toRotationMatrix();
}

void CopyImages(const Workspace& ws, const Scene& scene, const fs::path& dir) {
  fs::create_directories(dir);
  for (const SceneView& view : scene.views) WriteFileAtomic(dir / view.name, ReadFile(ws.ImagePath(view.name)));
}

}  // namespace

void ExportOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (format != "colmap-txt" && format != "colmap-bin" && format != "llff" && format != "transforms" && format != "3dgs-ply")
    throw Error(Msg() << "--format must be colmap-txt, colmap-bin, llff, transforms or 3dgs-ply, got '" << format << "'");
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
    // The layout colmap's own steps and Gaussian-splatting trainers read: images/ and sparse/0/.
    ColmapModel model = ColmapFromScene(scene);
    AddSfmPoints(ws, &model);
    const fs::path sparse = staged / "sparse/0";
    fs::create_directories(sparse);
    if (options.format == "colmap-txt") WriteColmapModelText(model, sparse);
    else WriteColmapModelBinary(model, sparse);
    CopyImages(ws, scene, staged / "images");
  } else if (options.format == "llff") {
    const std::vector<LlffRow> rows = PosesBoundsFromScene(scene);
    WritePosesBounds(rows, staged / "poses_bounds.npy");
    const SceneView& first = scene.views.front();
    const double ratio = static_cast<double>(first.source_camera.width) / first.camera.width;
    const int factor = static_cast<int>(std::lround(ratio));
    const bool integer = std::abs(ratio - factor) < 1e-9 && factor > 1;
    CopyImages(ws, scene, staged / (integer ? "images_" + std::to_string(factor) : std::string("images")));
  } else {
    // Self-contained, as nerfstudio's own data folders are: the images beside the file, the splits
    // by file name, and the sfm points (the initial point cloud splatfacto reads) where there are any.
    CopyImages(ws, scene, staged / "images");
    const Eigen::Matrix3d upright = UprightRotation(scene);
    Scene turned = scene;
    for (SceneView& v : turned.views) {
      v.cam_from_world.rotation = v.cam_from_world.rotation * upright.transpose();
      v.cam_from_world.centre = upright * v.cam_from_world.centre;
    }
    nlohmann::json transforms = TransformsJsonFromScene(turned, "images/");
    nlohmann::json applied = nlohmann::json::array();  // the workspace's world to the file's (nerfstudio's key)
    for (int r = 0; r < 3; ++r) applied.push_back({upright(r, 0), upright(r, 1), upright(r, 2), 0.0});
    transforms["applied_transform"] = applied;
    for (const char* split : {"train", "test"}) {
      nlohmann::json names = nlohmann::json::array();
      for (const SceneView& v : scene.views)
        if (v.split == split) names.push_back("images/" + v.name);
      transforms[std::string(split) + "_filenames"] = names;
    }
    ColmapModel points = ColmapFromScene(scene);
    AddSfmPoints(ws, &points);
    if (!points.points3d.empty()) {
      PointCloud cloud;
      for (const auto& [id, p] : points.points3d) {
        cloud.points.push_back((upright * p.xyz).cast<float>());
        cloud.colours.push_back({p.rgb[0], p.rgb[1], p.rgb[2]});
      }
      WritePly(staged / "sparse_pc.ply", cloud);
      transforms["ply_file_path"] = "sparse_pc.ply";
    }
    WriteFileAtomic(staged / "transforms.json", transforms.dump(2) + "\n");
  }
  staged.Commit();
  if (options.out.empty()) ws.WriteStage("export-" + options.format, DoneRecord(ws, {{"format", options.format}}, {}, {out}, timer));
  return out.string();
}

}  // namespace sparsenvs
