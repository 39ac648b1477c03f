#include "io/camera.h"

#include <cmath>

namespace sparsenvs {

bool Camera::has_distortion() const {
  for (double d : distortion)
    if (d != 0.0) return true;
  return false;
}

Camera Camera::Scaled(int new_width, int new_height) const {
  Camera scaled = *this;
  const double sx = static_cast<double>(new_width) / width;
  const double sy = static_cast<double>(new_height) / height;
  scaled.width = new_width;
  scaled.height = new_height;
  scaled.fx = fx * sx;
  scaled.fy = fy * sy;
  // With pixel centres at +0.5 the image edges map to 0 and width, so scaling is a pure multiply.
  scaled.cx = cx * sx;
  scaled.cy = cy * sy;
  return scaled;
}

Eigen::Matrix3d Camera::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

Eigen::Vector2d Camera::Project(const Eigen::Vector3d& point_in_cam) const {
  double x = point_in_cam.x() / point_in_cam.z();
  double y = point_in_cam.y() / point_in_cam.z();
  if (has_distortion()) {
    const auto [k1, k2, p1, p2] = distortion;
    const double r2 = x * x + y * y;
    const double radial = 1 + k1 * r2 + k2 * r2 * r2;
    const double xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
    const double yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
    x = xd;
    y = yd;
  }
  return {fx * x + cx, fy * y + cy};
}

Eigen::Vector3d Camera::Unproject(const Eigen::Vector2d& pixel) const {
  return {(pixel.x() - cx) / fx, (pixel.y() - cy) / fy, 1.0};
}

bool Camera::IsFinite() const {
  bool finite = std::isfinite(fx) && std::isfinite(fy) && std::isfinite(cx) && std::isfinite(cy);
  for (double d : distortion) finite = finite && std::isfinite(d);
  return finite;
}

Rigid3 Rigid3::FromRotationTranslation(const Eigen::Matrix3d& rotation, const Eigen::Vector3d& translation) {
  Rigid3 rigid;
  rigid.rotation = rotation;
  rigid.centre = -(rotation.transpose() * translation);
  return rigid;
}

Eigen::Matrix4d Rigid3::WorldFromCam() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = rotation.transpose();
  m.topRightCorner<3, 1>() = centre;
  return m;
}

bool Rigid3::IsFinite() const { return rotation.allFinite() && centre.allFinite(); }

double Rigid3::OrthonormalityError() const {
  return (rotation.transpose() * rotation - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
}

Rigid3 RigidFromColmap(const Eigen::Vector4d& qvec_wxyz, const Eigen::Vector3d& tvec) {
  const Eigen::Quaterniond q(qvec_wxyz(0), qvec_wxyz(1), qvec_wxyz(2), qvec_wxyz(3));
  return Rigid3::FromRotationTranslation(q.normalized().toRotationMatrix(), tvec);
}

Eigen::Vector4d ColmapQvec(const Rigid3& cam_from_world) {
  Eigen::Quaterniond q(cam_from_world.rotation);
  q.normalize();
  Eigen::Vector4d wxyz(q.w(), q.x(), q.y(), q.z());
  if (wxyz(0) < 0) wxyz = -wxyz;
  return wxyz;
}

// LLFF columns are the camera's [down, right, backwards] axes in world coordinates; OpenCV's
// camera-to-world axes are [right, down, forwards]. So the rows of cam_from_world's rotation are
// (right, down, forwards) = (col 1, col 0, -col 2): copies and sign flips only.
void CameraFromLlff(const Eigen::Matrix<double, 3, 5>& block, Camera* camera, Rigid3* cam_from_world) {
  cam_from_world->rotation.row(0) = block.col(1).transpose();
  cam_from_world->rotation.row(1) = block.col(0).transpose();
  cam_from_world->rotation.row(2) = -block.col(2).transpose();
  cam_from_world->centre = block.col(3);
  const double height = block(0, 4), width = block(1, 4), focal = block(2, 4);
  *camera = Camera{};
  camera->height = static_cast<int>(std::lround(height));
  camera->width = static_cast<int>(std::lround(width));
  camera->fx = camera->fy = focal;
  camera->cx = 0.5 * width;
  camera->cy = 0.5 * height;
}

Eigen::Matrix<double, 3, 5> LlffFromCamera(const Camera& camera, const Rigid3& cam_from_world) {
  Eigen::Matrix<double, 3, 5> block;
  block.col(0) = cam_from_world.rotation.row(1).transpose();
  block.col(1) = cam_from_world.rotation.row(0).transpose();
  block.col(2) = -cam_from_world.rotation.row(2).transpose();
  block.col(3) = cam_from_world.centre;
  block.col(4) << camera.height, camera.width, camera.fx;
  return block;
}

bool IsLlffRepresentable(const Camera& camera) {
  const double tol = 1e-9 * std::max(camera.width, camera.height);
  return std::abs(camera.fx - camera.fy) <= 1e-9 * camera.fx && std::abs(camera.cx - 0.5 * camera.width) <= tol &&
         std::abs(camera.cy - 0.5 * camera.height) <= tol && !camera.has_distortion();
}

// OpenGL camera axes (x right, y up, z back) -> OpenCV (x right, y down, z forward): flip y and z.
Rigid3 RigidFromOpenGlCamToWorld(const Eigen::Matrix4d& world_from_gl_cam) {
  Rigid3 rigid;
  rigid.rotation.row(0) = world_from_gl_cam.block<3, 1>(0, 0).transpose();
  rigid.rotation.row(1) = -world_from_gl_cam.block<3, 1>(0, 1).transpose();
  rigid.rotation.row(2) = -world_from_gl_cam.block<3, 1>(0, 2).transpose();
  rigid.centre = world_from_gl_cam.block<3, 1>(0, 3);
  return rigid;
}

Eigen::Matrix4d OpenGlCamToWorld(const Rigid3& cam_from_world) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 1>(0, 0) = cam_from_world.rotation.row(0).transpose();
  m.block<3, 1>(0, 1) = -cam_from_world.rotation.row(1).transpose();
  m.block<3, 1>(0, 2) = -cam_from_world.rotation.row(2).transpose();
  m.block<3, 1>(0, 3) = cam_from_world.centre;
  return m;
}

Camera CameraFromFieldOfView(int width, int height, double camera_angle_x) {
  Camera camera;
  camera.width = width;
  camera.height = height;
  camera.fx = camera.fy = 0.5 * width / std::tan(0.5 * camera_angle_x);
  camera.cx = 0.5 * width;
  camera.cy = 0.5 * height;
  return camera;
}

Rigid3 LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target, const Eigen::Vector3d& up) {
  const Eigen::Vector3d forward = (target - centre).normalized();
  const Eigen::Vector3d right = forward.cross(up).normalized();
  Rigid3 pose;
  pose.rotation.row(0) = right.transpose();
  pose.rotation.row(1) = forward.cross(right).transpose();
  pose.rotation.row(2) = forward.transpose();
  pose.centre = centre;
  return pose;
}

}  // namespace sparsenvs
