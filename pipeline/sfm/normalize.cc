#include "pipeline/sfm/normalize.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <set>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "io/digest.h"
#include "io/json_file.h"
#include "io/llff.h"
#include "pipeline/common/stage.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;
namespace {

// numpy.percentile's default: linear interpolation between the two nearest ranks.
double Percentile(std::vector<double> values, double percent) {
  std::sort(values.begin(), values.end());
  const double rank = percent / 100.0 * (values.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(rank)), hi = std::min(lo + 1, values.size() - 1);
  return values[lo] + (rank - lo) * (values[hi] - values[lo]);
}

// Depths of the model's points that project into the view's image.
std::vector<double> DepthsInFrustum(const ColmapModel& model, const SceneView& view) {
  std::vector<double> depths;
  for (const auto& [id, point] : model.points3d) {
    const Eigen::Vector3d x = view.cam_from_world * point.xyz;
    if (!(x.z() > 0)) continue;
    const Eigen::Vector2d pixel = view.camera.Project(x);
    if (pixel.x() >= 0 && pixel.x() < view.camera.width && pixel.y() >= 0 && pixel.y() < view.camera.height) depths.push_back(x.z());
  }
  return depths;
}

}  // namespace

void NormalizeOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
}

Scene ViewsOfModel(const ColmapModel& model, const std::set<std::string>& test_names, const std::string& origin) {
  Scene scene;
  for (const auto& [id, image] : model.images) {
    SceneView view;
    view.name = image.name;
    view.camera = view.source_camera = CameraFromColmap(model.cameras.at(image.camera_id));
    view.cam_from_world = RigidFromColmap(image.qvec, image.tvec);
    std::vector<double> depths;
    for (uint64_t pid : image.point3d_ids)
      if (pid != kInvalidPoint3DId) depths.push_back((view.cam_from_world * model.points3d.at(pid).xyz).z());
    if (depths.size() < 2) throw Error(Msg() << origin << ": image " << image.name << " sees fewer than 2 points");
    view.near = Percentile(depths, 0.1);
    view.far = Percentile(depths, 99.9);
    if (test_names.count(image.name)) {
      view.split = "test";
      // A registered photo observes only the points it matched, which can leave out the far ones
      // in its frustum: a far bound short of the background squeezes it onto the far plane. The
      // points in its frustum may widen the far bound; the near one stays its own, as a bound
      // too near costs the samples where inverse-depth sampling puts them most densely.
      const std::vector<double> in_frustum = DepthsInFrustum(model, view);
      if (in_frustum.size() >= 2) view.far = std::max(view.far, Percentile(in_frustum, 99.9));
    }
    if (!(view.near > 0)) view.near = 0.01 * view.far;  // points behind the camera: keep a positive bound
    scene.views.push_back(view);
  }
  std::sort(scene.views.begin(), scene.views.end(), [](const SceneView& a, const SceneView& b) { return a.name < b.name; });
  return scene;
}

namespace {

// Recentres the views on the average source camera and rescales them so that the smallest near
// bound is 1 / 0.75, as LLFF's loader does (bd_factor 0.75); returns scene_from_colmap and the scale.
std::pair<Eigen::Matrix4d, double> Recentre(Scene* scene) {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero(), forward = Eigen::Vector3d::Zero(), down = Eigen::Vector3d::Zero();
  double min_near = INFINITY;
  const std::vector<const SceneView*> sources = scene->Split("train");
  for (const SceneView* source : sources) {
    const SceneView& v = *source;
    centre += v.cam_from_world.centre / sources.size();
    forward += v.cam_from_world.rotation.row(2).transpose();
    down += v.cam_from_world.rotation.row(1).transpose();
    min_near = std::min(min_near, v.near);
  }
  const Eigen::Vector3d z = forward.normalized(), x = down.cross(z).normalized(), y = z.cross(x);
  Eigen::Matrix3d average_from_world;  // rows: the average camera's right, down, forward
  average_from_world.row(0) = x.transpose();
  average_from_world.row(1) = y.transpose();
  average_from_world.row(2) = z.transpose();
  const double scale = 1.0 / (0.75 * min_near);
  for (SceneView& v : scene->views) {
    v.cam_from_world.rotation = v.cam_from_world.rotation * average_from_world.transpose();
    v.cam_from_world.centre = scale * (average_from_world * (v.cam_from_world.centre - centre));
    v.near *= scale;
    v.far *= scale;
  }
  Eigen::Matrix4d scene_from_colmap = Eigen::Matrix4d::Identity();
  scene_from_colmap.topLeftCorner<3, 3>() = scale * average_from_world;
  scene_from_colmap.topRightCorner<3, 1>() = -scale * (average_from_world * centre);
  return {scene_from_colmap, scale};
}

}  // namespace

Scene Normalize(const NormalizeOptions& o) {
  const StageTimer timer;
  const Workspace ws(o.workspace);
  if (!fs::exists(ws.SparseDir() / "cameras.bin") && !fs::exists(ws.SparseDir() / "cameras.txt"))
    throw Error(Msg() << o.workspace << ": no COLMAP model (colmap/sparse/0); run `sparsenvs sfm` first");
  const ColmapModel model = ReadColmapModel(ws.SparseDir());
  std::set<std::string> registered;  // held-out photos, registered into the fixed model
  if (const auto reg = ws.ReadStage(StageName::kRegister))
    for (const std::string& name : reg->params.value("names", std::vector<std::string>{})) registered.insert(name);
  Scene scene = ViewsOfModel(model, registered, ws.SparseDir().string());
  const auto [scene_from_colmap, scale] = Recentre(&scene);
  scene.kind = ClassifySceneKind(scene.views);
  ValidateScene(scene, ws.SparseDir().string());
  json matrix = json::array();
  for (int r = 0; r < 4; ++r) matrix.push_back({scene_from_colmap(r, 0), scene_from_colmap(r, 1), scene_from_colmap(r, 2), scene_from_colmap(r, 3)});
  json views = {{"train", json::array()}, {"val", json::array()}, {"test", json::array()}};
  for (const SceneView& v : scene.views) views[v.split].push_back(v.name);
  // imgs2poses writes COLMAP's focal and drops radial distortion; so do we (cameras.json keeps it).
  Scene pinhole = scene;
  bool dropped_distortion = false;
  for (SceneView& v : pinhole.views) {
    dropped_distortion = dropped_distortion || v.source_camera.has_distortion();
    v.source_camera.distortion = {0, 0, 0, 0};
  }
  std::vector<LlffRow> rows;  // may refuse the camera: before anything is staged
  try {
    rows = PosesBoundsFromScene(pinhole);
  } catch (const Error& e) {
    throw Error(Msg() << ws.SparseDir().string() << ": " << e.what());
  }
  StagedDirectory staged(ws.SceneDir());
  WriteSceneJson(scene, staged / ws.CamerasPath().filename());
  WritePosesBounds(rows, staged / ws.PosesBoundsPath().filename());
  WriteFileAtomic(staged / ws.ViewsPath().filename(), views.dump(1) + "\n");
  WriteFileAtomic(staged / ws.NormalizationPath().filename(),
                  json{{"format", "sparsenvs-normalization"}, {"version", 1}, {"scene_from_colmap", matrix}, {"scale", scale},
                       {"note", "x_scene = scale * R_avg * (x_colmap - c_avg): recentred on the average camera, min near = 1/0.75"}}
                          .dump(1) + "\n");
  staged.Commit();
  StageRecord record = DoneRecord(ws, json::object(), {{ws.Relative(ws.SparseDir()), DigestDirectory(ws.SparseDir())}}, {ws.SceneDir()}, timer);
  if (dropped_distortion) record.message = "poses_bounds.npy leaves out the lens distortion (as imgs2poses does); cameras.json keeps it";
  ws.WriteStage(StageName::kNormalize, record);
  return scene;
}

Normalization ReadNormalization(const Workspace& ws) {
  const fs::path path = ws.NormalizationPath();
  if (!fs::exists(path)) throw Error(Msg() << path.string() << ": missing; run normalize (or import) again to write it");
  const nlohmann::json j = ReadJsonFile(path);
  const char* key = j.contains("scene_from_colmap") ? "scene_from_colmap" : "scene_from_source";
  Normalization n;
  try {
    for (int row = 0; row < 4; ++row)
      for (int col = 0; col < 4; ++col) n.scene_from_photos(row, col) = j.at(key).at(row).at(col).get<double>();
    n.scale = j.at("scale").get<double>();
  } catch (const nlohmann::json::exception&) {
    throw Error(Msg() << path.string() << ": no 4x4 'scene_from_colmap' (or 'scene_from_source') and 'scale'");
  }
  if (!n.scene_from_photos.allFinite() || !(n.scale > 0)) throw Error(Msg() << path.string() << ": '" << key << "' or 'scale' is not valid");
  return n;
}

}  // namespace sparsenvs
