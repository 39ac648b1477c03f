#pragma once
// The internal camera and pose types, and every conversion between them and the file conventions
// (COLMAP, LLFF, OpenGL/Blender/instant-ngp). All conversions live in camera.cc and nowhere else.
//
// Conventions (docs/design.md §2): OpenCV camera axes (x right, y down, z forward); pixel centres at +0.5,
// so the pixel (0, 0) covers [0, 1) x [0, 1); every transform is named a_from_b.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>

namespace sparsenvs {

// Pinhole intrinsics with optional OpenCV-order distortion (k1, k2, p1, p2).
struct Camera {
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::array<double, 4> distortion{0, 0, 0, 0};

  bool has_distortion() const;
  // The same camera for an image resized to new_width x new_height (pixel-centre convention kept).
  Camera Scaled(int new_width, int new_height) const;
  Eigen::Matrix3d K() const;
  // Pixel coordinates of a point in camera axes, distortion applied. z must be > 0.
  Eigen::Vector2d Project(const Eigen::Vector3d& point_in_cam) const;
  // Unit-depth ray direction (z = 1) through pixel coordinates, ignoring distortion.
  Eigen::Vector3d Unproject(const Eigen::Vector2d& pixel) const;
  bool IsFinite() const;
};

// A rigid transform cam_from_world: x_cam = rotation * (x_world - centre).
// It is stored as rotation + centre (not rotation + translation) because LLFF, Blender and
// instant-ngp store the camera centre: conversions to and from them are then exact permutations
// and sign flips, which makes LLFF -> internal -> LLFF bit-exact. COLMAP's t = -R c is derived.
struct Rigid3 {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();

  static Rigid3 FromRotationTranslation(const Eigen::Matrix3d& rotation, const Eigen::Vector3d& translation);
  Eigen::Vector3d translation() const { return -(rotation * centre); }
  Eigen::Vector3d operator*(const Eigen::Vector3d& x_world) const { return rotation * (x_world - centre); }
  // Optical axis (camera +z) in world coordinates.
  Eigen::Vector3d ViewDirection() const { return rotation.row(2).transpose(); }
  // The 4x4 world_from_cam matrix in OpenCV camera axes.
  Eigen::Matrix4d WorldFromCam() const;
  bool IsFinite() const;
  // Largest |R^T R - I| entry; a proper rotation has ~1e-15 and det +1.
  double OrthonormalityError() const;
};

// ---- COLMAP: cam_from_world as unit quaternion (qw, qx, qy, qz) and translation.
// A camera at `centre` looking at `target`, its image "up" as close to `up` as the view allows
// (OpenCV axes: right = forward x up, down = forward x right).
Rigid3 LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target, const Eigen::Vector3d& up);

Rigid3 RigidFromColmap(const Eigen::Vector4d& qvec_wxyz, const Eigen::Vector3d& tvec);
// Returns the quaternion with qw >= 0, as COLMAP normalises it.
Eigen::Vector4d ColmapQvec(const Rigid3& cam_from_world);

// ---- LLFF: a 3x5 block [down | right | backwards | centre | (H, W, focal)] in world coordinates.
// The camera is returned at the H x W resolution the block names, principal point at the centre.
void CameraFromLlff(const Eigen::Matrix<double, 3, 5>& block, Camera* camera, Rigid3* cam_from_world);
// Inverse of CameraFromLlff. LLFF has one focal and a centred principal point: callers must check
// IsLlffRepresentable first if the camera may have fx != fy, an offset principal point or distortion.
Eigen::Matrix<double, 3, 5> LlffFromCamera(const Camera& camera, const Rigid3& cam_from_world);
bool IsLlffRepresentable(const Camera& camera);

// ---- OpenGL camera axes (x right, y up, z backwards), used by Blender and instant-ngp:
// a 4x4 camera-to-world matrix.
Rigid3 RigidFromOpenGlCamToWorld(const Eigen::Matrix4d& world_from_gl_cam);
Eigen::Matrix4d OpenGlCamToWorld(const Rigid3& cam_from_world);

// ---- Blender NeRF-synthetic intrinsics: horizontal field of view, square pixels, centred.
Camera CameraFromFieldOfView(int width, int height, double camera_angle_x);

}  // namespace sparsenvs
