#include "io/camera.h"

#include <gtest/gtest.h>

#include <cmath>

namespace sparsenvs {
namespace {

Camera TestCamera() {
  Camera c;
  c.width = 640, c.height = 480, c.fx = 500, c.fy = 400, c.cx = 320, c.cy = 240;
  return c;
}

// A camera at the origin looking along world +x, with image "down" along world -z.
Rigid3 LookingAlongX() {
  Rigid3 pose;
  pose.rotation << 0, -1, 0,  // right   = -y
      0, 0, -1,               // down    = -z
      1, 0, 0;                // forward = +x
  return pose;
}

TEST(CameraTest, ProjectsWhereThePinholeFormulaSays) {
  const Camera camera = TestCamera();
  const Rigid3 pose = LookingAlongX();
  // World (5, -1, 0.5) is 5 ahead, 1 to the right (-y), 0.5 up (+z): camera (1, -0.5, 5).
  const Eigen::Vector3d in_cam = pose * Eigen::Vector3d(5, -1, 0.5);
  EXPECT_NEAR(in_cam.x(), 1, 1e-15);
  EXPECT_NEAR(in_cam.y(), -0.5, 1e-15);
  EXPECT_NEAR(in_cam.z(), 5, 1e-15);
  const Eigen::Vector2d pixel = camera.Project(in_cam);
  EXPECT_NEAR(pixel.x(), 500 * 1.0 / 5 + 320, 1e-12);   // 420
  EXPECT_NEAR(pixel.y(), 400 * -0.5 / 5 + 240, 1e-12);  // 200
  // Unproject inverts Project on the unit-depth plane.
  EXPECT_TRUE(camera.Unproject(pixel).isApprox(in_cam / 5, 1e-12));
}

TEST(CameraTest, CentreAndTranslationAgree) {
  Rigid3 pose = LookingAlongX();
  pose.centre = Eigen::Vector3d(1, 2, 3);
  // The camera centre maps to the camera-frame origin; t = -R c.
  EXPECT_LT((pose * pose.centre).norm(), 1e-15);
  const Rigid3 again = Rigid3::FromRotationTranslation(pose.rotation, pose.translation());
  EXPECT_TRUE(again.centre.isApprox(pose.centre, 1e-15));
  EXPECT_TRUE(pose.ViewDirection().isApprox(Eigen::Vector3d(1, 0, 0)));
  const Eigen::Vector3d centre_column = pose.WorldFromCam().topRightCorner<3, 1>();
  EXPECT_TRUE(centre_column.isApprox(pose.centre));
}

TEST(CameraTest, PixelCentreConventionSurvivesScaling) {
  // The top-left image corner is (0, 0) and the bottom-right corner (W, H) at every resolution.
  const Camera full = TestCamera();
  const Camera half = full.Scaled(320, 240);
  const Eigen::Vector3d corner_ray = full.Unproject({0, 0});
  EXPECT_TRUE(half.Project(corner_ray).isApprox(Eigen::Vector2d(0, 0)));
  const Eigen::Vector3d far_corner = full.Unproject({640, 480});
  EXPECT_TRUE(half.Project(far_corner).isApprox(Eigen::Vector2d(320, 240)));
  EXPECT_DOUBLE_EQ(half.fx, 250);
  EXPECT_DOUBLE_EQ(half.fy, 200);
}

TEST(CameraTest, DistortionFollowsTheOpenCvModel) {
  Camera camera = TestCamera();
  camera.distortion = {0.1, 0.01, 0.001, 0.002};
  const double x = 0.2, y = -0.1, r2 = x * x + y * y;
  const double radial = 1 + 0.1 * r2 + 0.01 * r2 * r2;
  const double xd = x * radial + 2 * 0.001 * x * y + 0.002 * (r2 + 2 * x * x);
  const double yd = y * radial + 0.001 * (r2 + 2 * y * y) + 2 * 0.002 * x * y;
  const Eigen::Vector2d pixel = camera.Project({x * 3, y * 3, 3});
  EXPECT_NEAR(pixel.x(), 500 * xd + 320, 1e-12);
  EXPECT_NEAR(pixel.y(), 400 * yd + 240, 1e-12);
}

TEST(CameraTest, ColmapQuaternionOfAQuarterTurnAboutZ) {
  // q = (cos 45deg, 0, 0, sin 45deg) rotates x onto y.
  const double s = std::sqrt(0.5);
  const Rigid3 pose = RigidFromColmap({s, 0, 0, s}, {1, 2, 3});
  Eigen::Matrix3d expected;
  expected << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  EXPECT_TRUE(pose.rotation.isApprox(expected, 1e-15));
  EXPECT_TRUE(pose.translation().isApprox(Eigen::Vector3d(1, 2, 3), 1e-15));
  // COLMAP normalises to qw >= 0: a negated quaternion is the same rotation and comes back positive.
  const Rigid3 negated = RigidFromColmap({-s, 0, 0, -s}, {1, 2, 3});
  EXPECT_TRUE(ColmapQvec(negated).isApprox(Eigen::Vector4d(s, 0, 0, s), 1e-15));
}

TEST(CameraTest, LlffColumnsAreDownRightBack) {
  // An LLFF camera with identity-like axes: down = +y, right = +x, back = -z is OpenCV's identity.
  Eigen::Matrix<double, 3, 5> block;
  block << 0, 1, 0, 7, 300,  // col 0 down = (0,1,0), col 1 right = (1,0,0), col 2 back = (0,0,-1)
      1, 0, 0, 8, 400,       //
      0, 0, -1, 9, 350;      // centre (7, 8, 9); H 300, W 400, focal 350
  Camera camera;
  Rigid3 pose;
  CameraFromLlff(block, &camera, &pose);
  EXPECT_TRUE(pose.rotation.isApprox(Eigen::Matrix3d::Identity()));
  EXPECT_TRUE(pose.centre.isApprox(Eigen::Vector3d(7, 8, 9)));
  EXPECT_EQ(camera.width, 400);
  EXPECT_EQ(camera.height, 300);
  EXPECT_EQ(camera.fx, 350);
  EXPECT_EQ(camera.cx, 200);
  EXPECT_EQ(camera.cy, 150);
  EXPECT_TRUE(IsLlffRepresentable(camera));
  const Eigen::Matrix<double, 3, 5> back = LlffFromCamera(camera, pose);
  EXPECT_EQ(back, block);  // exact: copies and sign flips only
}

TEST(CameraTest, OpenGlCameraLooksDownMinusZWithYUp) {
  const Rigid3 pose = RigidFromOpenGlCamToWorld(Eigen::Matrix4d::Identity());
  const Camera camera = TestCamera();
  EXPECT_TRUE(camera.Project(pose * Eigen::Vector3d(0, 0, -5)).isApprox(Eigen::Vector2d(320, 240)));
  EXPECT_GT(camera.Project(pose * Eigen::Vector3d(1, 0, -5)).x(), 320);  // +x is right
  EXPECT_LT(camera.Project(pose * Eigen::Vector3d(0, 1, -5)).y(), 240);  // +y is up: smaller row
  EXPECT_LT((pose * Eigen::Vector3d(0, 0, 5)).z(), 0);                   // +z is behind
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topRightCorner<3, 1>() << 1, 2, 3;
  EXPECT_EQ(OpenGlCamToWorld(RigidFromOpenGlCamToWorld(m)), m);
}

TEST(CameraTest, FieldOfViewGivesTheTangentFocal) {
  const Camera camera = CameraFromFieldOfView(800, 800, 2 * std::atan(0.5));
  EXPECT_NEAR(camera.fx, 800, 1e-9);  // 0.5 W / tan(fov/2) = 400 / 0.5
  EXPECT_EQ(camera.cx, 400);
}

}  // namespace
}  // namespace sparsenvs
