#include "pipeline/nvs/camera_path.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

std::vector<Rigid3> CameraPath(const TrainingScene& scene, const std::vector<int>& views, int frames) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero(), forward = Eigen::Vector3d::Zero(), up = Eigen::Vector3d::Zero();
  double near = 1e300, far = 0;
  for (int i : views) {
    const TrainingView& v = scene.views[i];
    mean += v.cam_from_world.centre / views.size();
    forward += v.cam_from_world.ViewDirection();
    up -= v.cam_from_world.rotation.row(1).transpose();
    near = std::min(near, v.near);
    far = std::max(far, v.far);
  }
  std::vector<Rigid3> path;
  if (scene.kind == SceneKind::kForwardFacing) {
    forward.normalize();
    up = (up - up.dot(forward) * forward).normalized();
    const Rigid3 average = LookAt(mean, mean + forward, up);
    Eigen::Vector3d radii;
    for (int axis = 0; axis < 3; ++axis) {
      std::vector<double> offsets;
      for (int i : views) offsets.push_back(std::abs((average * scene.views[i].cam_from_world.centre)[axis]));
      std::sort(offsets.begin(), offsets.end());
      radii[axis] = std::max(offsets[std::min<size_t>(offsets.size() - 1, static_cast<size_t>(0.9 * offsets.size()))], 1e-3 * near);
    }
    const double close = 0.9 * near, infinity = 5 * far, dt = 0.75;
    const double focus = 1 / ((1 - dt) / close + dt / infinity);
    const Eigen::Vector3d target = mean + focus * forward;
    for (int f = 0; f < frames; ++f) {
      const double t = 2 * M_PI * 2 * f / frames;  // two turns, as LLFF's render_path_spiral
      const Eigen::Vector3d offset(std::cos(t) * radii[0], std::sin(t) * radii[1], std::sin(0.5 * t) * radii[2]);
      path.push_back(LookAt(mean + average.rotation.transpose() * offset, target, up));
    }
  } else {
    up.normalize();  // around an object the viewing directions cancel out: only "up" is averaged
    // Centre: the point closest to every optical axis (least squares).
    Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    for (int i : views) {
      const Eigen::Vector3d d = scene.views[i].cam_from_world.ViewDirection(), c = scene.views[i].cam_from_world.centre;
      const Eigen::Matrix3d p = Eigen::Matrix3d::Identity() - d * d.transpose();
      a += p;
      b += p * c;
    }
    const Eigen::Vector3d centre = a.fullPivLu().isInvertible() ? Eigen::Vector3d(a.fullPivLu().solve(b)) : Eigen::Vector3d(mean + forward.normalized());
    double radius = 0, height = 0;
    for (int i : views) {
      const Eigen::Vector3d offset = scene.views[i].cam_from_world.centre - centre;
      height += offset.dot(up) / views.size();
      radius += (offset - offset.dot(up) * up).norm() / views.size();
    }
    const Eigen::Vector3d start = ((mean - centre) - (mean - centre).dot(up) * up).normalized();
    const Eigen::Vector3d side = up.cross(start);
    for (int f = 0; f < frames; ++f) {
      const double t = 2 * M_PI * f / frames;
      const Eigen::Vector3d c = centre + height * up + radius * (std::cos(t) * start + std::sin(t) * side);
      path.push_back(LookAt(c, centre, up));
    }
  }
  return path;
}

}  // namespace sparsenvs
