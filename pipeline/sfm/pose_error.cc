#include "pipeline/sfm/pose_error.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/llff.h"
#include "io/workspace.h"
#include "pipeline/common/photos.h"

namespace sparsenvs {
namespace {

double AngleDeg(const Eigen::Matrix3d& r) { return std::acos(std::clamp((r.trace() - 1) / 2, -1.0, 1.0)) * 180 / M_PI; }

}  // namespace

Scene ReferenceFromPosesBounds(const std::string& poses_bounds, const std::vector<std::string>& names) {
  const std::vector<LlffRow> rows = ReadPosesBounds(poses_bounds);
  if (rows.size() != names.size())
    throw Error(Msg() << poses_bounds << ": has " << rows.size() << " rows but " << names.size() << " names were given");
  Scene scene;
  for (size_t i = 0; i < rows.size(); ++i) {
    SceneView v;
    v.name = names[i];
    CameraFromLlff(rows[i].block, &v.source_camera, &v.cam_from_world);
    v.camera = v.source_camera;
    v.near = rows[i].near;
    v.far = rows[i].far;
    scene.views.push_back(v);
  }
  return scene;
}

std::vector<PoseError> ComparePoses(const Scene& estimated, const Scene& reference) {
  std::vector<const SceneView*> est, ref;
  for (const SceneView& e : estimated.views)
    if (const SceneView* r = reference.Find(e.name)) est.push_back(&e), ref.push_back(r);
  const int n = static_cast<int>(est.size());
  if (n < 2) throw Error(Msg() << "only " << n << " estimated views have a reference pose of the same name");
  Eigen::Matrix3Xd src(3, n), dst(3, n);
  for (int i = 0; i < n; ++i) src.col(i) = est[i]->cam_from_world.centre, dst.col(i) = ref[i]->cam_from_world.centre;
  Eigen::Matrix3d a;  // rotation of the similarity
  double scale = 1;
  Eigen::Vector3d translation;
  if (n >= 3) {
    const Eigen::Matrix4d sim = Eigen::umeyama(src, dst, true);
    scale = std::cbrt(sim.topLeftCorner<3, 3>().determinant());
    a = sim.topLeftCorner<3, 3>() / scale;
    translation = sim.topRightCorner<3, 1>();
  } else {
    // Two cameras fix the scale by their baseline; the rotation comes from the cameras' own axes.
    const Eigen::Matrix3d r = ref[0]->cam_from_world.rotation.transpose() * est[0]->cam_from_world.rotation;
    a = r;
    scale = (dst.col(1) - dst.col(0)).norm() / std::max((src.col(1) - src.col(0)).norm(), 1e-300);
    translation = dst.col(0) - scale * a * src.col(0);
  }
  double extent = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) extent = std::max(extent, (dst.col(i) - dst.col(j)).norm());
  std::vector<PoseError> errors;
  for (int i = 0; i < n; ++i) {
    PoseError e;
    e.name = est[i]->name;
    // world_ref = s A world_est + t, so cam_from_world_ref's rotation is R_est A^T.
    e.rotation_deg = AngleDeg(ref[i]->cam_from_world.rotation * (est[i]->cam_from_world.rotation * a.transpose()).transpose());
    e.centre_percent = 100 * (scale * a * src.col(i) + translation - dst.col(i)).norm() / std::max(extent, 1e-300);
    const double ref_focal = ref[i]->camera.fx * est[i]->camera.width / ref[i]->camera.width;
    e.focal_percent = 100 * std::abs(est[i]->camera.fx / ref_focal - 1);
    for (int j = 0; j < n; ++j) {
      const Eigen::Matrix3d r_est = est[i]->cam_from_world.rotation * est[j]->cam_from_world.rotation.transpose();
      const Eigen::Matrix3d r_ref = ref[i]->cam_from_world.rotation * ref[j]->cam_from_world.rotation.transpose();
      e.relative_rotation_deg = std::max(e.relative_rotation_deg, AngleDeg(r_ref * r_est.transpose()));
    }
    errors.push_back(e);
  }
  return errors;
}

void PoseErrorOptions::Check() const {
  if (workspace.empty() || reference.empty()) throw Error("need --workspace and --reference");
}

std::string PoseErrorCsv(const PoseErrorOptions& o) {
  const Workspace ws(o.workspace);
  ws.RequireScene();
  std::vector<std::string> names;
  if (!o.names.empty()) {
    std::istringstream in(ReadFile(o.names));
    for (std::string line; std::getline(in, line);)
      if (!line.empty()) names.push_back(line);
  } else {
    for (const auto& p : ListImages(std::filesystem::path(o.reference).parent_path() / "images")) names.push_back(p.filename().string());
  }
  std::string csv = "view,rotation_deg,centre_percent,focal_percent,relative_rotation_deg\n";
  for (const PoseError& e : ComparePoses(ReadSceneJson(ws.CamerasPath()), ReferenceFromPosesBounds(o.reference, names))) {
    char line[256];
    std::snprintf(line, sizeof(line), "%s,%.4f,%.4f,%.4f,%.4f\n", e.name.c_str(), e.rotation_deg, e.centre_percent, e.focal_percent,
                  e.relative_rotation_deg);
    csv += line;
  }
  return csv;
}

}  // namespace sparsenvs
