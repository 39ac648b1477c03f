#include "io/scene.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <set>
#include <type_traits>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/json_file.h"

namespace sparsenvs {
namespace {

using nlohmann::json;

json CameraToJson(const Camera& c) {
  return {{"width", c.width}, {"height", c.height}, {"fx", c.fx}, {"fy", c.fy}, {"cx", c.cx}, {"cy", c.cy},
          {"distortion", c.distortion}};
}

// Reads a required field, with a message that names the file and the JSON path.
template <typename T>
T Field(const json& j, const char* key, const std::string& where) {
  if (!j.is_object() || !j.contains(key)) throw Error(Msg() << where << ": missing field '" << key << "'");
  if constexpr (std::is_arithmetic_v<T>) {
    T value{};
    if (!GetChecked(j.at(key), &value))
      throw Error(Msg() << where << ": field '" << key << "' has the wrong type" << (j.at(key).is_number() ? " or is out of range" : ""));
    return value;
  } else {
    try {
      return j.at(key).get<T>();
    } catch (const json::exception&) {
      throw Error(Msg() << where << ": field '" << key << "' has the wrong type");
    }
  }
}

Camera CameraFromJson(const json& j, const std::string& where) {
  Camera c;
  c.width = Field<int>(j, "width", where);
  c.height = Field<int>(j, "height", where);
  c.fx = Field<double>(j, "fx", where);
  c.fy = Field<double>(j, "fy", where);
  c.cx = Field<double>(j, "cx", where);
  c.cy = Field<double>(j, "cy", where);
  if (j.contains("distortion")) c.distortion = Field<std::array<double, 4>>(j, "distortion", where);
  return c;
}

}  // namespace

const SceneView* Scene::Find(const std::string& name) const {
  for (const SceneView& view : views)
    if (view.name == name) return &view;
  return nullptr;
}

std::vector<const SceneView*> Scene::Split(const std::string& split) const {
  std::vector<const SceneView*> out;
  for (const SceneView& view : views)
    if (view.split == split) out.push_back(&view);
  return out;
}

const char* ToString(SceneKind kind) { return kind == SceneKind::kObject ? "object" : "forward"; }

SceneKind ClassifySceneKind(const std::vector<SceneView>& views) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const SceneView& view : views) mean += view.cam_from_world.ViewDirection();
  if (mean.norm() < 1e-9) return SceneKind::kObject;
  mean.normalize();
  const double cos_limit = std::cos(50.0 * M_PI / 180.0);
  for (const SceneView& view : views)
    if (view.cam_from_world.ViewDirection().dot(mean) < cos_limit) return SceneKind::kObject;
  return SceneKind::kForwardFacing;
}

void ValidateScene(const Scene& scene, const std::string& origin) {
  if (scene.views.empty()) throw Error(Msg() << origin << ": the scene has no views");
  std::set<std::string> names;
  for (const SceneView& v : scene.views) {
    const std::string where = origin + ": view '" + v.name + "'";
    if (v.name.empty()) throw Error(Msg() << origin << ": a view has an empty name");
    if (!names.insert(v.name).second) throw Error(Msg() << where << " appears twice");
    for (const Camera* c : {&v.camera, &v.source_camera}) {
      if (!c->IsFinite() || c->width < 1 || c->height < 1 || c->fx <= 0 || c->fy <= 0)
        throw Error(Msg() << where << " has an invalid camera (size " << c->width << "x" << c->height << ", fx " << c->fx << ", fy " << c->fy << ")");
    }
    if (!v.cam_from_world.IsFinite()) throw Error(Msg() << where << " has NaN or Inf in its pose");
    if (v.cam_from_world.OrthonormalityError() > 1e-4 || v.cam_from_world.rotation.determinant() < 0)
      throw Error(Msg() << where << " has a pose whose rotation is not a rotation matrix");
    if (!(std::isfinite(v.near) && std::isfinite(v.far) && v.near > 0 && v.far > v.near))
      throw Error(Msg() << where << " has bounds near=" << v.near << " far=" << v.far << ", not 0 < near < far");
    if (v.split != "train" && v.split != "val" && v.split != "test")
      throw Error(Msg() << where << " has unknown split '" << v.split << "'");
  }
}

json SceneToJson(const Scene& scene) {
  json views = json::array();
  for (const SceneView& v : scene.views) {
    json rotation = json::array();
    for (int r = 0; r < 3; ++r) rotation.push_back({v.cam_from_world.rotation(r, 0), v.cam_from_world.rotation(r, 1), v.cam_from_world.rotation(r, 2)});
    views.push_back({{"name", v.name},
                     {"split", v.split},
                     {"camera", CameraToJson(v.camera)},
                     {"source_camera", CameraToJson(v.source_camera)},
                     {"cam_from_world", {{"rotation", rotation}, {"centre", {v.cam_from_world.centre.x(), v.cam_from_world.centre.y(), v.cam_from_world.centre.z()}}}},
                     {"near", v.near},
                     {"far", v.far}});
  }
  json out = {{"format", "sparsenvs-cameras"},
              {"version", 1},
              {"conventions", "OpenCV camera axes (x right, y down, z forward); x_cam = rotation * (x_world - centre); pixel centres at +0.5"},
              {"kind", ToString(scene.kind)},
              {"views", views}};
  if (scene.background) out["background"] = *scene.background;
  return out;
}

Scene SceneFromJson(const json& j, const std::string& origin) {
  if (Field<std::string>(j, "format", origin) != "sparsenvs-cameras") throw Error(Msg() << origin << ": not a sparsenvs cameras file");
  const int version = Field<int>(j, "version", origin);
  if (version != 1) throw Error(Msg() << origin << ": cameras file version " << version << " is not supported (expected 1)");
  Scene scene;
  const std::string kind = Field<std::string>(j, "kind", origin);
  if (kind != "forward" && kind != "object") throw Error(Msg() << origin << ": unknown scene kind '" << kind << "'");
  scene.kind = kind == "object" ? SceneKind::kObject : SceneKind::kForwardFacing;
  if (j.contains("background")) {
    const auto background = Field<std::array<float, 3>>(j, "background", origin);
    for (float c : background)
      if (!(c >= 0 && c <= 1)) throw Error(Msg() << origin << ": 'background' must be three values in [0, 1]");
    scene.background = background;
  }
  const json views = Field<json>(j, "views", origin);
  if (!views.is_array()) throw Error(Msg() << origin << ": 'views' is not a list");
  for (size_t i = 0; i < views.size(); ++i) {
    const json& jv = views[i];
    const std::string where = origin + ": views[" + std::to_string(i) + "]";
    SceneView v;
    v.name = Field<std::string>(jv, "name", where);
    v.split = Field<std::string>(jv, "split", where);
    v.camera = CameraFromJson(Field<json>(jv, "camera", where), where + ".camera");
    v.source_camera = CameraFromJson(Field<json>(jv, "source_camera", where), where + ".source_camera");
    const json pose = Field<json>(jv, "cam_from_world", where);
    const auto rotation = Field<std::array<std::array<double, 3>, 3>>(pose, "rotation", where + ".cam_from_world");
    const auto centre = Field<std::array<double, 3>>(pose, "centre", where + ".cam_from_world");
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) v.cam_from_world.rotation(r, c) = rotation[r][c];
    v.cam_from_world.centre = Eigen::Vector3d(centre[0], centre[1], centre[2]);
    v.near = Field<double>(jv, "near", where);
    v.far = Field<double>(jv, "far", where);
    scene.views.push_back(v);
  }
  ValidateScene(scene, origin);
  return scene;
}

Scene ReadSceneJson(const std::filesystem::path& path) {
  return SceneFromJson(ReadJsonFile(path), path.string());
}

void WriteSceneJson(const Scene& scene, const std::filesystem::path& path) {
  WriteFileAtomic(path, SceneToJson(scene).dump(1) + "\n");
}

void SetBoundsFromCameraGeometry(std::vector<SceneView>* views) {
  // Least-squares point closest to every optical axis: sum_i (I - d_i d_i^T)(x - c_i) = 0.
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  Eigen::Vector3d mean_centre = Eigen::Vector3d::Zero(), mean_dir = Eigen::Vector3d::Zero();
  for (const SceneView& v : *views) {
    const Eigen::Vector3d d = v.cam_from_world.ViewDirection();
    const Eigen::Matrix3d p = Eigen::Matrix3d::Identity() - d * d.transpose();
    a += p;
    b += p * v.cam_from_world.centre;
    mean_centre += v.cam_from_world.centre;
    mean_dir += d;
  }
  mean_centre /= views->size();
  Eigen::Vector3d centre;
  // `a` is symmetric positive semi-definite; its eigenvalues come sorted ascending.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(a);
  const bool well_posed = eigen.eigenvalues()(0) > 1e-3 * eigen.eigenvalues()(2);
  std::vector<double> distances;
  if (well_posed) {
    centre = a.ldlt().solve(b);
    for (const SceneView& v : *views) distances.push_back((centre - v.cam_from_world.centre).norm());
  }
  // Parallel axes (a forward-facing rig) leave the centre undetermined along them: use the camera
  // spread as the scale instead.
  if (!well_posed || distances.empty()) {
    double spread = 0;
    for (const SceneView& v : *views) spread = std::max(spread, (v.cam_from_world.centre - mean_centre).norm());
    distances.assign(1, std::max(spread * 4, 1e-6));
  }
  std::nth_element(distances.begin(), distances.begin() + distances.size() / 2, distances.end());
  const double median = std::max(distances[distances.size() / 2], 1e-9);
  for (SceneView& v : *views) {
    v.near = 0.1 * median;
    v.far = 2.5 * median;
  }
}

}  // namespace sparsenvs
