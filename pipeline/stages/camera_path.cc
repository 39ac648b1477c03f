#include "pipeline/stages/camera_path.h"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "io/check.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

void CheckPathKind(const std::string& kind) {
  if (kind != "auto" && kind != "spiral" && kind != "orbit" && kind != "through-sources")
    throw Error(Msg() << "--path must be auto, spiral, orbit or through-sources, not '" << kind << "'");
}

namespace {

// From view to view along the direction their centres spread most: Catmull-Rom through the centres
// (end points repeated), slerp between consecutive rotations.
std::vector<Rigid3> ThroughViews(const TrainingScene& scene, std::vector<int> views, int frames) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int i : views) mean += scene.views[i].cam_from_world.centre / views.size();
  Eigen::Matrix3d spread = Eigen::Matrix3d::Zero();
  for (int i : views) {
    const Eigen::Vector3d d = scene.views[i].cam_from_world.centre - mean;
    spread += d * d.transpose();
  }
  const Eigen::Vector3d axis = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(spread).eigenvectors().col(2);
  std::stable_sort(views.begin(), views.end(), [&](int a, int b) {
    return scene.views[a].cam_from_world.centre.dot(axis) < scene.views[b].cam_from_world.centre.dot(axis);
  });
  const int n = static_cast<int>(views.size());
  auto centre = [&](int k) { return scene.views[views[std::clamp(k, 0, n - 1)]].cam_from_world.centre; };
  std::vector<Rigid3> path;
  for (int f = 0; f < frames; ++f) {
    const double u = frames > 1 ? static_cast<double>(f) * (n - 1) / (frames - 1) : 0;
    const int k = std::min(static_cast<int>(std::floor(u)), n - 2);
    const double t = u - k;
    const Eigen::Vector3d p0 = centre(k - 1), p1 = centre(k), p2 = centre(k + 1), p3 = centre(k + 2);
    const double t2 = t * t, t3 = t2 * t;
    Rigid3 pose;
    pose.centre = 0.5 * (2 * p1 + (p2 - p0) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t2 + (3 * p1 - p0 - 3 * p2 + p3) * t3);
    const Eigen::Quaterniond q1(scene.views[views[k]].cam_from_world.rotation), q2(scene.views[views[k + 1]].cam_from_world.rotation);
    pose.rotation = q1.slerp(t, q2).normalized().toRotationMatrix();
    path.push_back(pose);
  }
  return path;
}

}  // namespace

std::vector<Rigid3> CameraPath(const TrainingScene& scene, const std::vector<int>& views, int frames, const std::string& kind,
                               double orbit_radius) {
  CheckPathKind(kind);
  if (kind == "through-sources" && views.size() >= 2) return ThroughViews(scene, views, frames);
  const bool spiral = kind == "spiral" || (kind == "auto" && scene.kind == SceneKind::kForwardFacing);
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
  if (spiral) {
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
    if (orbit_radius > 0) radius = orbit_radius;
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
