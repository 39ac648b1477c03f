#pragma once
// Triangle meshes for the furniture training scenes, and a CPU z-buffer rasteriser for them.
//
// A Mesh holds one vertex array (positions, optional per-vertex normals and texture coordinates),
// triangles with a material each, and the materials (a diffuse colour and an optional texture).
// Rasterize draws it through a pinhole camera (docs/design.md §2 conventions: OpenCV axes, pixel centres at
// +0.5) with supersampling, perspective-correct attribute interpolation, clipping at a near plane,
// and Lambert + ambient shading under directional lights. Everything is in single precision: the
// scenes are unit-sized and rendered at a few hundred pixels.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <vector>

#include "io/camera.h"

namespace sparsenvs {

struct Material {
  Eigen::Vector3f diffuse{0.8f, 0.8f, 0.8f};  // RGB albedo where there is no texture
  cv::Mat texture;                            // CV_32FC3 RGB in [0, 1]; empty: none. Replaces `diffuse` where present.
};

struct Mesh {
  std::vector<Eigen::Vector3f> positions;
  std::vector<Eigen::Vector3f> normals;  // empty, or one per position (need not be unit)
  std::vector<Eigen::Vector2f> uvs;      // empty, or one per position; v points up the image (OBJ)
  std::vector<Eigen::Vector3i> triangles;
  std::vector<int> triangle_material;  // one per triangle, an index into `materials`
  std::vector<Material> materials;

  bool empty() const { return triangles.empty(); }
  // x -> transform * x for the positions; normals by the inverse transpose of its linear part.
  void Transform(const Eigen::Affine3f& transform);
  // Appends `other` (its materials included). Where only one side has normals or uvs, the other
  // side's vertices get zeros (a zero normal means "use the face normal").
  void Append(const Mesh& other);
  // The bounding box's centre moved to the origin, then scaled so that the farthest vertex is at
  // distance 1. Returns the scale applied.
  float NormalizeToUnitSphere();
  // Farthest vertex distance from `centre`.
  float Radius(const Eigen::Vector3f& centre) const;
  Eigen::AlignedBox3f Bounds() const;
  // Checks the indices, sizes and finiteness; throws sparsenvs::Error saying what is wrong.
  void Check() const;
};

// A textured, axis-aligned quad: corners at centre +- half_u * u_axis +- half_v * v_axis, texture
// coordinates running 0..u_repeat and 0..v_repeat across it (the texture repeats).
Mesh MakeQuad(const Eigen::Vector3f& centre, const Eigen::Vector3f& u_axis, const Eigen::Vector3f& v_axis, float half_u, float half_v,
              const Material& material, float u_repeat = 1, float v_repeat = 1);

struct DirectionalLight {
  Eigen::Vector3f towards_light;  // world direction from the surface towards the light (unit)
  float intensity = 1;
};

struct RasterOptions {
  int supersample = 2;  // s x s samples per pixel
  float near = 1e-3f;   // clipping plane, camera z
  float ambient = 0.3f;
  std::vector<DirectionalLight> lights;
};

struct RasterImage {
  cv::Mat rgb;    // CV_32FC3: the mean colour of the covered samples (straight, not premultiplied); 0 where none
  cv::Mat alpha;  // CV_32F: covered fraction of the pixel's samples
  cv::Mat depth;  // CV_32F: mean camera z of the covered samples; 0 where none
};

// Surfaces are two-sided (the normal is turned towards the camera before shading).
// Texture lookups are bilinear with wrap-around.
RasterImage Rasterize(const Mesh& mesh, const Camera& camera, const Rigid3& cam_from_world, const RasterOptions& options);

// Bilinear lookup with wrap-around; v = 0 is the bottom row of the image, as in OBJ.
Eigen::Vector3f SampleTexture(const cv::Mat& texture, const Eigen::Vector2f& uv);

}  // namespace sparsenvs
