// The rasteriser against hand-computed geometry: silhouettes, depths, texture lookups (perspective-
// correct), near-plane clipping, occlusion and Lambert shading, with expected values computed here
// by ray casting in double precision, independently of the rasteriser's interpolation.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>

#include "io/check.h"
#include "pipeline/datagen/mesh.h"

namespace sparsenvs {
namespace {
using Eigen::Vector3d;
using Eigen::Vector3f;

Camera MakeCamera(int width, int height, double f) {
  Camera c;
  c.width = width;
  c.height = height;
  c.fx = c.fy = f;
  c.cx = 0.5 * width;
  c.cy = 0.5 * height;
  return c;
}

// A 16 x 16 texture whose red channel is the texel centre's u and green its v (v up): bilinear
// interpolation reproduces u and v exactly between the outermost texel centres.
cv::Mat UvTexture() {
  cv::Mat t(16, 16, CV_32FC3);
  for (int r = 0; r < 16; ++r)
    for (int c = 0; c < 16; ++c) t.at<cv::Vec3f>(r, c) = {(c + 0.5f) / 16, 1 - (r + 0.5f) / 16, 0.25f};
  return t;
}

RasterOptions Unlit(int supersample = 2) {
  RasterOptions o;
  o.supersample = supersample;
  o.ambient = 1;  // colour = albedo
  return o;
}

// An axis-aligned cube of half-size 1 at the origin, each face a quad with its own texture coordinates.
Mesh Cube(const Material& material) {
  Mesh cube;
  const Vector3f axes[3] = {Vector3f::UnitX(), Vector3f::UnitY(), Vector3f::UnitZ()};
  for (int a = 0; a < 3; ++a)
    for (float sign : {-1.f, 1.f}) cube.Append(MakeQuad(sign * axes[a], axes[(a + 1) % 3], axes[(a + 2) % 3], 1, 1, material));
  return cube;
}

TEST(Rasterize, CubeSilhouetteDepthAndTexture) {
  // Camera 5 in front of the cube's -z face, looking along +z: that face (z = -1, depth 4) spans
  // x, y in [-1, 1], i.e. pixels 16..47 for f = 64 on a 64 x 64 image; the side faces hide behind it.
  Material m;
  m.texture = UvTexture();
  const Mesh cube = Cube(m);
  Rigid3 pose;
  pose.centre = Vector3d(0, 0, -5);
  const Camera camera = MakeCamera(64, 64, 64);
  const RasterImage image = Rasterize(cube, camera, pose, Unlit());
  for (int y = 0; y < 64; ++y)
    for (int x = 0; x < 64; ++x) {
      const bool inside = x >= 16 && x < 48 && y >= 16 && y < 48;
      ASSERT_FLOAT_EQ(image.alpha.at<float>(y, x), inside ? 1.f : 0.f) << x << "," << y;
      if (!inside) {
        EXPECT_EQ(image.depth.at<float>(y, x), 0.f);
        continue;
      }
      EXPECT_NEAR(image.depth.at<float>(y, x), 4.0, 1e-5);
      // The -z face is MakeQuad(-z, u = x axis, v = y axis): u runs with world x, v with world y.
      const double wx = (x + 0.5 - 32) / 16, wy = (y + 0.5 - 32) / 16;
      const double u = (wx + 1) / 2, v = (wy + 1) / 2;
      if (u < 1.0 / 32 || u > 31.0 / 32 || v < 1.0 / 32 || v > 31.0 / 32) continue;  // bilinear wraps there
      const cv::Vec3f c = image.rgb.at<cv::Vec3f>(y, x);
      EXPECT_NEAR(c[0], u, 1e-5) << x << "," << y;
      EXPECT_NEAR(c[1], v, 1e-5) << x << "," << y;
    }
}

TEST(Rasterize, TiltedPlaneIsPerspectiveCorrect) {
  // A plane through (0, 0, 4) turned 60 degrees about y: texture coordinates across it vary
  // non-linearly in the image. Expected values: the ray through each sample intersected with the
  // plane in double precision, averaged over the pixel's samples as the rasteriser does.
  const double angle = M_PI / 3;
  const Vector3d centre(0, 0, 4), u_axis(std::cos(angle), 0, std::sin(angle)), v_axis(0, 1, 0);
  const double half = 1.5;
  Material m;
  m.texture = UvTexture();
  const Mesh plane = MakeQuad(centre.cast<float>(), u_axis.cast<float>(), v_axis.cast<float>(), half, half, m);
  const Camera camera = MakeCamera(80, 60, 60);
  const int s = 2;
  const RasterImage image = Rasterize(plane, camera, Rigid3(), Unlit(s));
  const Vector3d normal = u_axis.cross(v_axis);
  double worst_u = 0, worst_depth = 0, worst_affine = 0;
  int checked = 0;
  for (int y = 0; y < 60; ++y)
    for (int x = 0; x < 80; ++x) {
      double u_sum = 0, z_sum = 0;
      int hits = 0;
      for (int sy = 0; sy < s; ++sy)
        for (int sx = 0; sx < s; ++sx) {
          const Vector3d d((x + (sx + 0.5) / s - camera.cx) / camera.fx, (y + (sy + 0.5) / s - camera.cy) / camera.fy, 1);
          const double t = normal.dot(centre) / normal.dot(d);
          const Vector3d p = t * d - centre;
          const double a = p.dot(u_axis), b = p.dot(v_axis);
          if (std::abs(a) > half || std::abs(b) > half) continue;
          u_sum += (a + half) / (2 * half);
          z_sum += t;  // d has z = 1, so t is the depth
          ++hits;
        }
      if (hits != s * s) continue;  // edge pixels: coverage is checked in the cube test
      const double u = u_sum / hits, z = z_sum / hits;
      if (u < 1.0 / 32 || u > 31.0 / 32) continue;
      ASSERT_FLOAT_EQ(image.alpha.at<float>(y, x), 1.f);
      worst_u = std::max(worst_u, std::abs(image.rgb.at<cv::Vec3f>(y, x)[0] - u));
      worst_depth = std::max(worst_depth, std::abs(image.depth.at<float>(y, x) - z) / z);
      // What affine (screen-space) interpolation would give: u linear in the image column between
      // the plane's two vertical edges, for contrast.
      const double xl = camera.fx * (centre.x() - half * u_axis.x()) / (centre.z() - half * u_axis.z()) + camera.cx;
      const double xr = camera.fx * (centre.x() + half * u_axis.x()) / (centre.z() + half * u_axis.z()) + camera.cx;
      worst_affine = std::max(worst_affine, std::abs((x + 0.5 - xl) / (xr - xl) - u));
      ++checked;
    }
  EXPECT_GT(checked, 500);
  EXPECT_LT(worst_u, 2e-4);
  EXPECT_LT(worst_depth, 1e-4);
  EXPECT_GT(worst_affine, 0.05);  // the check above would catch affine interpolation
}

TEST(Rasterize, FloorThroughTheNearPlaneAndOcclusion) {
  // A floor 1 below the camera (y down) extending behind it, and a wall at z = 20: every pixel sees
  // one or the other; the floor is clipped at the near plane. Depth per sample: the floor's
  // h f / (row - cy) below the horizon where nearer than the wall, else 20.
  Material floor_material, wall_material;
  floor_material.diffuse = Vector3f(1, 0, 0);
  wall_material.diffuse = Vector3f(0, 0, 1);
  Mesh scene = MakeQuad(Vector3f(0, 1, 0), Vector3f::UnitX(), Vector3f::UnitZ(), 100, 100, floor_material);
  scene.Append(MakeQuad(Vector3f(0, 0, 20), Vector3f::UnitX(), Vector3f::UnitY(), 100, 100, wall_material));
  const Camera camera = MakeCamera(64, 48, 40);
  const int s = 2;
  const RasterImage image = Rasterize(scene, camera, Rigid3(), Unlit(s));
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) {
      double z_sum = 0, red = 0;
      for (int sy = 0; sy < s; ++sy) {
        const double row = y + (sy + 0.5) / s;
        const double floor_z = row > camera.cy ? camera.fy / (row - camera.cy) : INFINITY;
        const bool floor = floor_z < 20;
        z_sum += s * (floor ? floor_z : 20.0);
        red += s * (floor ? 1.0 : 0.0);
      }
      ASSERT_FLOAT_EQ(image.alpha.at<float>(y, x), 1.f) << x << "," << y;
      EXPECT_NEAR(image.depth.at<float>(y, x), z_sum / (s * s), 1e-3 * z_sum / (s * s)) << x << "," << y;
      EXPECT_NEAR(image.rgb.at<cv::Vec3f>(y, x)[0], red / (s * s), 1e-6) << x << "," << y;
    }
}

TEST(Rasterize, TurnedCamerasSeeFloorOrWallEverywhere) {
  // The forward-facing furniture layout: cameras off the origin looking slightly down, a floor quad
  // reaching behind them and a wall whose top corners are behind them too (both clipped at the
  // near plane, their clipped vertices projected millions of pixels away): no pixel may be left
  // uncovered. (Projecting in single precision, the third barycentric as 1 - the others, left
  // wedges uncovered here.)
  Material m;
  std::mt19937 rng(1);
  auto uniform = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  for (int trial = 0; trial < 100; ++trial) {
    const double depth = uniform(3, 5), floor_y = uniform(0.9, 1.5), wall_z = depth + uniform(1.5, 3);
    Mesh scene = MakeQuad(Vector3f(0, static_cast<float>(floor_y), static_cast<float>(depth)), Vector3f::UnitX(), Vector3f::UnitZ(), 25, 25, m);
    scene.Append(MakeQuad(Vector3f(0, 0, static_cast<float>(wall_z)), Vector3f::UnitX(), -Vector3f::UnitY(), 25, 25, m));
    const Camera camera = MakeCamera(200, 150, uniform(85, 115));
    const double spacing = uniform(0.08, 0.15) * depth / 4;
    const Vector3d centre(uniform(-3, 3) * spacing, uniform(-3, 3) * spacing, uniform(-0.1, 0.1) * spacing);
    const Rigid3 pose = LookAt(centre, Vector3d(uniform(-0.05, 0.05), uniform(0.1, 0.2), 1) * depth, Vector3d(0, -1, 0));
    const RasterImage image = Rasterize(scene, camera, pose, Unlit());
    int uncovered = 0;
    for (int y = 0; y < camera.height; ++y)
      for (int x = 0; x < camera.width; ++x) uncovered += image.alpha.at<float>(y, x) < 1;
    ASSERT_EQ(uncovered, 0) << "trial " << trial;
  }
}

TEST(Rasterize, LambertAndAmbient) {
  // A plane facing the camera (normal -z towards it), a light 60 degrees off the normal:
  // colour = albedo (ambient + intensity cos 60); a light from behind adds nothing.
  Material m;
  m.diffuse = Vector3f(0.8f, 0.5f, 0.2f);
  const Mesh plane = MakeQuad(Vector3f(0, 0, 3), Vector3f::UnitX(), Vector3f::UnitY(), 2, 2, m);
  RasterOptions o;
  o.ambient = 0.2f;
  o.lights = {{Vector3f(std::sin(M_PI / 3), 0, -std::cos(M_PI / 3)), 0.6f}, {Vector3f(0, 0, 1), 5.f}};
  const RasterImage image = Rasterize(plane, MakeCamera(16, 16, 8), Rigid3(), o);
  const float shade = 0.2f + 0.6f * 0.5f;
  const cv::Vec3f c = image.rgb.at<cv::Vec3f>(8, 8);
  EXPECT_NEAR(c[0], 0.8 * shade, 1e-6);
  EXPECT_NEAR(c[1], 0.5 * shade, 1e-6);
  EXPECT_NEAR(c[2], 0.2 * shade, 1e-6);
}

TEST(Rasterize, NearerSurfaceWinsWhateverTheDrawingOrder) {
  Material near_material, far_material;
  near_material.diffuse = Vector3f(1, 1, 1);
  far_material.diffuse = Vector3f(0, 0, 0);
  const Mesh near_quad = MakeQuad(Vector3f(0, 0, 2), Vector3f::UnitX(), Vector3f::UnitY(), 0.5, 0.5, near_material);
  const Mesh far_quad = MakeQuad(Vector3f(0, 0, 4), Vector3f::UnitX(), Vector3f::UnitY(), 3, 3, far_material);
  for (bool near_first : {true, false}) {
    Mesh scene = near_first ? near_quad : far_quad;
    scene.Append(near_first ? far_quad : near_quad);
    const RasterImage image = Rasterize(scene, MakeCamera(32, 32, 32), Rigid3(), Unlit());
    // The near quad covers |x|, |y| <= 0.25 * 32 = 8 pixels around the centre.
    EXPECT_FLOAT_EQ(image.rgb.at<cv::Vec3f>(16, 16)[0], 1.f);
    EXPECT_NEAR(image.depth.at<float>(16, 16), 2.0, 1e-5);
    EXPECT_FLOAT_EQ(image.rgb.at<cv::Vec3f>(2, 2)[0], 0.f);
    EXPECT_NEAR(image.depth.at<float>(2, 2), 4.0, 1e-5);
  }
}

TEST(Mesh, NormalizeToUnitSphereAndTransformNormals) {
  Material m;
  Mesh cube = Cube(m);
  cube.Transform(Eigen::Affine3f(Eigen::Translation3f(3, -2, 7) * Eigen::Scaling(Vector3f(2, 4, 8))));
  const float scale = cube.NormalizeToUnitSphere();
  EXPECT_NEAR(scale, 1 / std::sqrt(4.f + 16 + 64), 1e-6);
  EXPECT_NEAR(cube.Radius(Vector3f::Zero()), 1.0, 1e-6);
  EXPECT_LT(cube.Bounds().center().norm(), 1e-6);
  // Normals stay perpendicular to their faces under a non-uniform scale.
  for (const Eigen::Vector3i& t : cube.triangles) {
    const Vector3f e1 = cube.positions[t[1]] - cube.positions[t[0]], e2 = cube.positions[t[2]] - cube.positions[t[0]];
    EXPECT_LT(std::abs(cube.normals[t[0]].normalized().dot(e1.normalized())), 1e-6);
    EXPECT_LT(std::abs(cube.normals[t[0]].normalized().dot(e2.normalized())), 1e-6);
  }
  EXPECT_NO_THROW(cube.Check());
  cube.triangles[0][1] = 1000;
  EXPECT_THROW(cube.Check(), Error);
}

TEST(SampleTexture, BilinearWithWrapAround) {
  cv::Mat t(2, 2, CV_32FC3);
  t.at<cv::Vec3f>(0, 0) = {0, 0, 0};  // top-left: v = 1
  t.at<cv::Vec3f>(0, 1) = {1, 0, 0};
  t.at<cv::Vec3f>(1, 0) = {0, 1, 0};  // bottom-left: v = 0
  t.at<cv::Vec3f>(1, 1) = {1, 1, 0};
  // Texel centres at u, v = 0.25 / 0.75.
  EXPECT_TRUE(SampleTexture(t, {0.25f, 0.25f}).isApprox(Vector3f(0, 1, 0)));
  EXPECT_TRUE(SampleTexture(t, {0.75f, 0.75f}).isApprox(Vector3f(1, 0, 0)));
  EXPECT_TRUE(SampleTexture(t, {0.5f, 0.5f}).isApprox(Vector3f(0.5f, 0.5f, 0)));
  // u = 1.0 sits halfway between the last texel and the first (wrapped): red 0.5.
  EXPECT_NEAR(SampleTexture(t, {1.0f, 0.25f}).x(), 0.5f, 1e-6);
  EXPECT_TRUE(SampleTexture(t, {1.25f, -0.75f}).isApprox(SampleTexture(t, {0.25f, 0.25f})));
}

}  // namespace
}  // namespace sparsenvs
