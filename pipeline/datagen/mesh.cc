#include "pipeline/datagen/mesh.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "io/check.h"

namespace sparsenvs {
using Eigen::Vector2f;
using Eigen::Vector3f;

void Mesh::Transform(const Eigen::Affine3f& transform) {
  for (Vector3f& p : positions) p = transform * p;
  const Eigen::Matrix3f normal_map = transform.linear().inverse().transpose();
  for (Vector3f& n : normals) n = normal_map * n;
}

void Mesh::Append(const Mesh& other) {
  const int offset = static_cast<int>(positions.size()), material_offset = static_cast<int>(materials.size());
  const bool with_normals = !normals.empty() || !other.normals.empty(), with_uvs = !uvs.empty() || !other.uvs.empty();
  if (with_normals) normals.resize(positions.size(), Vector3f::Zero());
  if (with_uvs) uvs.resize(positions.size(), Vector2f::Zero());
  positions.insert(positions.end(), other.positions.begin(), other.positions.end());
  if (with_normals) {
    if (other.normals.empty()) normals.resize(positions.size(), Vector3f::Zero());
    else normals.insert(normals.end(), other.normals.begin(), other.normals.end());
  }
  if (with_uvs) {
    if (other.uvs.empty()) uvs.resize(positions.size(), Vector2f::Zero());
    else uvs.insert(uvs.end(), other.uvs.begin(), other.uvs.end());
  }
  for (const Eigen::Vector3i& t : other.triangles) triangles.push_back(t.array() + offset);
  for (int m : other.triangle_material) triangle_material.push_back(m + material_offset);
  materials.insert(materials.end(), other.materials.begin(), other.materials.end());
}

Eigen::AlignedBox3f Mesh::Bounds() const {
  Eigen::AlignedBox3f box;
  for (const Vector3f& p : positions) box.extend(p);
  return box;
}

float Mesh::Radius(const Vector3f& centre) const {
  float r = 0;
  for (const Vector3f& p : positions) r = std::max(r, (p - centre).norm());
  return r;
}

float Mesh::NormalizeToUnitSphere() {
  const Vector3f centre = Bounds().center();
  const float radius = Radius(centre);
  if (!(radius > 0) || !std::isfinite(radius)) throw Error("the mesh has no extent");
  Transform(Eigen::Affine3f(Eigen::Scaling(1 / radius) * Eigen::Translation3f(-centre)));
  return 1 / radius;
}

void Mesh::Check() const {
  if (!normals.empty() && normals.size() != positions.size()) throw Error("normals and positions differ in count");
  if (!uvs.empty() && uvs.size() != positions.size()) throw Error("texture coordinates and positions differ in count");
  if (triangle_material.size() != triangles.size()) throw Error("a triangle without a material");
  for (const Vector3f& p : positions)
    if (!p.allFinite()) throw Error("a vertex position is not finite");
  const int n = static_cast<int>(positions.size()), m = static_cast<int>(materials.size());
  for (const Eigen::Vector3i& t : triangles)
    if (t.minCoeff() < 0 || t.maxCoeff() >= n) throw Error(Msg() << "a triangle's vertex index is outside 0.." << n - 1);
  for (int i : triangle_material)
    if (i < 0 || i >= m) throw Error(Msg() << "a triangle's material index is outside 0.." << m - 1);
  for (const Material& material : materials)
    if (!material.texture.empty() && material.texture.type() != CV_32FC3) throw Error("a texture is not CV_32FC3");
}

Mesh MakeQuad(const Vector3f& centre, const Vector3f& u_axis, const Vector3f& v_axis, float half_u, float half_v, const Material& material,
              float u_repeat, float v_repeat) {
  Mesh mesh;
  const Vector3f normal = u_axis.cross(v_axis).normalized();
  for (int corner = 0; corner < 4; ++corner) {
    const float a = (corner == 1 || corner == 2) ? 1.f : 0.f, b = corner >= 2 ? 1.f : 0.f;
    mesh.positions.push_back(centre + (2 * a - 1) * half_u * u_axis + (2 * b - 1) * half_v * v_axis);
    mesh.uvs.emplace_back(a * u_repeat, b * v_repeat);
    mesh.normals.push_back(normal);
  }
  mesh.triangles = {{0, 1, 2}, {0, 2, 3}};
  mesh.triangle_material = {0, 0};
  mesh.materials = {material};
  return mesh;
}

Vector3f SampleTexture(const cv::Mat& texture, const Vector2f& uv) {
  const int w = texture.cols, h = texture.rows;
  const float x = uv.x() * w - 0.5f, y = (1 - uv.y()) * h - 0.5f;
  if (!std::isfinite(x) || !std::isfinite(y)) return Vector3f::Zero();
  const float fx = std::floor(x), fy = std::floor(y), tx = x - fx, ty = y - fy;
  auto wrap = [](long i, int n) { return static_cast<int>(((i % n) + n) % n); };
  const int x0 = wrap(static_cast<long>(fx), w), x1 = wrap(static_cast<long>(fx) + 1, w);
  const int y0 = wrap(static_cast<long>(fy), h), y1 = wrap(static_cast<long>(fy) + 1, h);
  auto at = [&](int yy, int xx) {
    const cv::Vec3f& p = texture.at<cv::Vec3f>(yy, xx);
    return Vector3f(p[0], p[1], p[2]);
  };
  return (1 - ty) * ((1 - tx) * at(y0, x0) + tx * at(y0, x1)) + ty * ((1 - tx) * at(y1, x0) + tx * at(y1, x1));
}

namespace {

// A vertex in camera axes with its barycentric coordinates in the original (unclipped) triangle.
struct ClipVertex {
  Vector3f p;
  Vector3f lambda;
};

class SampleBuffer {
 public:
  SampleBuffer(int width, int height)
      : width_(width), height_(height), depth_(static_cast<size_t>(width) * height, std::numeric_limits<float>::infinity()),
        triangle_(depth_.size(), -1), lambda_(depth_.size()) {}

  // Draws a triangle whose vertices are all in front of the near plane, in pixel units of this buffer.
  void Draw(const ClipVertex& a, const ClipVertex& b, const ClipVertex& c, int triangle, float fx, float fy, float cx, float cy) {
    const ClipVertex* v[3] = {&a, &b, &c};
    double sx[3], sy[3], inv_z[3];
    for (int k = 0; k < 3; ++k) {
      inv_z[k] = 1.0 / v[k]->p.z();
      sx[k] = fx * v[k]->p.x() * inv_z[k] + cx;
      sy[k] = fy * v[k]->p.y() * inv_z[k] + cy;
    }
    // Edge functions: e_k(p) is twice the signed area of (p, the edge opposite vertex k). Each is
    // evaluated from its own edge's end points (not as 1 - the others), so that an edge shared by
    // two triangles gets the same test from both and a vertex projected far away by the near
    // plane cannot disturb the tests of the edges it is not on.
    auto edge = [&](int i, int j, double px, double py) { return (sx[j] - sx[i]) * (py - sy[i]) - (sy[j] - sy[i]) * (px - sx[i]); };
    const double area = edge(0, 1, sx[2], sy[2]);
    if (!(std::abs(area) > 1e-12) || !std::isfinite(area)) return;
    const double min_x = std::min({sx[0], sx[1], sx[2]}), max_x = std::max({sx[0], sx[1], sx[2]});
    const double min_y = std::min({sy[0], sy[1], sy[2]}), max_y = std::max({sy[0], sy[1], sy[2]});
    // Pixel i's sample sits at i + 0.5; the box is clamped to the image before any conversion to int.
    const int x0 = static_cast<int>(std::ceil(std::max(min_x - 0.5, 0.0))), x1 = static_cast<int>(std::floor(std::min(max_x - 0.5, width_ - 1.0)));
    const int y0 = static_cast<int>(std::ceil(std::max(min_y - 0.5, 0.0))), y1 = static_cast<int>(std::floor(std::min(max_y - 0.5, height_ - 1.0)));
    const double inv_area = 1 / area;
    for (int y = y0; y <= y1; ++y) {
      const double py = y + 0.5;
      for (int x = x0; x <= x1; ++x) {
        const double px = x + 0.5;
        const double w0 = edge(1, 2, px, py) * inv_area, w1 = edge(2, 0, px, py) * inv_area, w2 = edge(0, 1, px, py) * inv_area;
        if (w0 < 0 || w1 < 0 || w2 < 0) continue;
        // Perspective-correct weights: screen-space weights over z, renormalised.
        const double q0 = w0 * inv_z[0], q1 = w1 * inv_z[1], q2 = w2 * inv_z[2], sum = q0 + q1 + q2;
        const float z = static_cast<float>(1 / sum);
        const size_t i = static_cast<size_t>(y) * width_ + x;
        if (!(z < depth_[i])) continue;
        depth_[i] = z;
        triangle_[i] = triangle;
        lambda_[i] = (static_cast<float>(q0 / sum) * a.lambda + static_cast<float>(q1 / sum) * b.lambda + static_cast<float>(q2 / sum) * c.lambda);
      }
    }
  }

  int width() const { return width_; }
  int height() const { return height_; }
  float depth(size_t i) const { return depth_[i]; }
  int triangle(size_t i) const { return triangle_[i]; }
  const Vector3f& lambda(size_t i) const { return lambda_[i]; }

 private:
  int width_, height_;
  std::vector<float> depth_;
  std::vector<int> triangle_;
  std::vector<Vector3f> lambda_;
};

// Sutherland-Hodgman against z >= near; a triangle becomes at most a quad. Returns the vertex count.
int ClipNear(const ClipVertex (&in)[3], float near, ClipVertex (&out)[4]) {
  int n = 0;
  for (int k = 0; k < 3; ++k) {
    const ClipVertex& a = in[k];
    const ClipVertex& b = in[(k + 1) % 3];
    const bool a_in = a.p.z() >= near, b_in = b.p.z() >= near;
    if (a_in) out[n++] = a;
    if (a_in != b_in) {
      const float t = (near - a.p.z()) / (b.p.z() - a.p.z());
      out[n++] = {a.p + t * (b.p - a.p), a.lambda + t * (b.lambda - a.lambda)};
      out[n - 1].p.z() = near;
    }
  }
  return n;
}

}  // namespace

RasterImage Rasterize(const Mesh& mesh, const Camera& camera, const Rigid3& cam_from_world, const RasterOptions& o) {
  const int s = std::max(1, o.supersample);
  SampleBuffer buffer(camera.width * s, camera.height * s);
  const float fx = static_cast<float>(camera.fx * s), fy = static_cast<float>(camera.fy * s);
  const float cx = static_cast<float>(camera.cx * s), cy = static_cast<float>(camera.cy * s);
  const Eigen::Matrix3f rotation = cam_from_world.rotation.cast<float>();
  const Vector3f centre = cam_from_world.centre.cast<float>();
  std::vector<Vector3f> in_cam(mesh.positions.size());
  for (size_t i = 0; i < in_cam.size(); ++i) in_cam[i] = rotation * (mesh.positions[i] - centre);

  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    const Eigen::Vector3i& tri = mesh.triangles[t];
    const ClipVertex corners[3] = {{in_cam[tri[0]], Vector3f::UnitX()}, {in_cam[tri[1]], Vector3f::UnitY()}, {in_cam[tri[2]], Vector3f::UnitZ()}};
    ClipVertex clipped[4];
    const int n = ClipNear(corners, o.near, clipped);
    for (int k = 1; k + 1 < n; ++k) buffer.Draw(clipped[0], clipped[k], clipped[k + 1], static_cast<int>(t), fx, fy, cx, cy);
  }

  RasterImage image;
  image.rgb = cv::Mat(camera.height, camera.width, CV_32FC3, cv::Scalar::all(0));
  image.alpha = cv::Mat(camera.height, camera.width, CV_32F, cv::Scalar(0));
  image.depth = cv::Mat(camera.height, camera.width, CV_32F, cv::Scalar(0));
  const bool has_normals = !mesh.normals.empty(), has_uvs = !mesh.uvs.empty();
  for (int y = 0; y < camera.height; ++y)
    for (int x = 0; x < camera.width; ++x) {
      Vector3f colour_sum = Vector3f::Zero();
      float depth_sum = 0;
      int covered = 0;
      for (int sy = 0; sy < s; ++sy)
        for (int sx = 0; sx < s; ++sx) {
          const size_t i = static_cast<size_t>(y * s + sy) * buffer.width() + (x * s + sx);
          const int t = buffer.triangle(i);
          if (t < 0) continue;
          const Eigen::Vector3i& tri = mesh.triangles[t];
          const Vector3f& l = buffer.lambda(i);
          const Vector3f point = l[0] * mesh.positions[tri[0]] + l[1] * mesh.positions[tri[1]] + l[2] * mesh.positions[tri[2]];
          Vector3f normal = Vector3f::Zero();
          if (has_normals) normal = l[0] * mesh.normals[tri[0]] + l[1] * mesh.normals[tri[1]] + l[2] * mesh.normals[tri[2]];
          if (!(normal.squaredNorm() > 1e-20f))
            normal = (mesh.positions[tri[1]] - mesh.positions[tri[0]]).cross(mesh.positions[tri[2]] - mesh.positions[tri[0]]);
          normal.normalize();
          if (normal.dot(centre - point) < 0) normal = -normal;
          const Material& material = mesh.materials[mesh.triangle_material[t]];
          Vector3f albedo = material.diffuse;
          if (!material.texture.empty() && has_uvs)
            albedo = SampleTexture(material.texture, l[0] * mesh.uvs[tri[0]] + l[1] * mesh.uvs[tri[1]] + l[2] * mesh.uvs[tri[2]]);
          float shade = o.ambient;
          for (const DirectionalLight& light : o.lights) shade += light.intensity * std::max(0.f, normal.dot(light.towards_light));
          colour_sum += (albedo * shade).cwiseMin(1.f).cwiseMax(0.f);
          depth_sum += buffer.depth(i);
          ++covered;
        }
      if (covered == 0) continue;
      const Vector3f c = colour_sum / static_cast<float>(covered);
      image.rgb.at<cv::Vec3f>(y, x) = {c.x(), c.y(), c.z()};
      image.alpha.at<float>(y, x) = static_cast<float>(covered) / static_cast<float>(s * s);
      image.depth.at<float>(y, x) = depth_sum / static_cast<float>(covered);
    }
  return image;
}

}  // namespace sparsenvs
