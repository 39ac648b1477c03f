#include "pipeline/datagen/synth.h"

#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <random>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/image_io.h"
#include "io/llff.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using Eigen::Vector3d;
namespace {

// A procedural albedo: a sum of a few random sinusoids (smooth) or a checker, in two colours.
struct Texture {
  Vector3d a, b;
  Eigen::Matrix<double, 3, 3> frequencies;  // rows: wave vectors
  Vector3d phases;
  bool checker = false;
  double checker_scale = 4;

  Vector3d At(const Vector3d& p) const {
    double t;
    if (checker) {
      const int s = static_cast<int>(std::floor(p.x() * checker_scale)) + static_cast<int>(std::floor(p.y() * checker_scale)) +
                    static_cast<int>(std::floor(p.z() * checker_scale));
      t = (s & 1) ? 0.85 : 0.15;
    } else {
      t = 0.5;
      for (int k = 0; k < 3; ++k) t += 0.5 / 3 * std::sin(frequencies.row(k).dot(p) + phases(k));
    }
    return a * t + b * (1 - t);
  }
};

enum class Shape { kSphere, kBox, kPlane, kCylinder };

struct Primitive {
  Shape shape = Shape::kSphere;
  Vector3d centre = Vector3d::Zero();  // sphere/box/cylinder centre; a point on a plane
  Vector3d size = Vector3d::Zero();  // sphere: radius in x; box: half extents; cylinder: radius in x, half length in z; plane: unused
  Eigen::Matrix3d world_from_local = Eigen::Matrix3d::Identity();  // orientation; plane: z axis is the normal; cylinder: z axis is the axis
  Texture texture;
  // Blinn-Phong highlight added to the diffuse shade (white, the light's colour); 0: matte.
  double specular = 0, shininess = 1;
};

struct Hit {
  double t = INFINITY;
  Vector3d normal, point;
  const Primitive* primitive = nullptr;
};

void Intersect(const Primitive& p, const Vector3d& o, const Vector3d& d, Hit* hit) {
  if (p.shape == Shape::kSphere) {
    const Vector3d oc = o - p.centre;
    const double b = oc.dot(d), c = oc.squaredNorm() - p.size.x() * p.size.x(), disc = b * b - c;
    if (disc < 0) return;
    const double t = -b - std::sqrt(disc);
    if (t > 1e-6 && t < hit->t) *hit = {t, (o + t * d - p.centre).normalized(), o + t * d, &p};
  } else if (p.shape == Shape::kPlane) {
    const Vector3d n = p.world_from_local.col(2);
    const double denom = n.dot(d);
    if (std::abs(denom) < 1e-12) return;
    const double t = n.dot(p.centre - o) / denom;
    if (t > 1e-6 && t < hit->t) *hit = {t, denom < 0 ? n : -n, o + t * d, &p};
  } else if (p.shape == Shape::kCylinder) {
    // Capped cylinder in its frame: the side from the quadratic in x and y, the caps as planes z = +-h.
    const Vector3d lo = p.world_from_local.transpose() * (o - p.centre), ld = p.world_from_local.transpose() * d;
    const double r = p.size.x(), h = p.size.z();
    double best = hit->t;
    Vector3d n_local = Vector3d::Zero();  // set with best; read only where a hit set it
    const double a = ld.x() * ld.x() + ld.y() * ld.y();
    if (a > 1e-12) {
      const double b = lo.x() * ld.x() + lo.y() * ld.y(), c = lo.x() * lo.x() + lo.y() * lo.y() - r * r, disc = b * b - a * c;
      if (disc >= 0) {
        const double t = (-b - std::sqrt(disc)) / a;
        if (t > 1e-6 && t < best && std::abs(lo.z() + t * ld.z()) <= h) best = t, n_local = Vector3d(lo.x() + t * ld.x(), lo.y() + t * ld.y(), 0) / r;
      }
    }
    if (std::abs(ld.z()) > 1e-12)
      for (double side : {-1.0, 1.0}) {
        const double t = (side * h - lo.z()) / ld.z();
        const Vector3d q = lo + t * ld;
        if (t > 1e-6 && t < best && q.x() * q.x() + q.y() * q.y() <= r * r) best = t, n_local = Vector3d(0, 0, side);
      }
    if (best < hit->t) *hit = {best, p.world_from_local * n_local, o + best * d, &p};
  } else {
    // Slab test in the box's frame.
    const Vector3d lo = p.world_from_local.transpose() * (o - p.centre), ld = p.world_from_local.transpose() * d;
    double t0 = -INFINITY, t1 = INFINITY;
    int axis = 0;
    for (int k = 0; k < 3; ++k) {
      if (std::abs(ld(k)) < 1e-12) {
        if (std::abs(lo(k)) > p.size(k)) return;
        continue;
      }
      double a = (-p.size(k) - lo(k)) / ld(k), b = (p.size(k) - lo(k)) / ld(k);
      if (a > b) std::swap(a, b);
      if (a > t0) t0 = a, axis = k;
      t1 = std::min(t1, b);
    }
    if (t0 > t1 || t0 < 1e-6 || t0 >= hit->t) return;
    Vector3d n_local = Vector3d::Zero();
    n_local(axis) = ld(axis) > 0 ? -1 : 1;
    *hit = {t0, p.world_from_local * n_local, o + t0 * d, &p};
  }
}

class SceneBuilder {
 public:
  explicit SceneBuilder(int seed) : rng_(static_cast<unsigned>(seed)) {}
  double Uniform(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng_); }
  int Int(int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng_); }

  Texture RandomTexture() {
    Texture t;
    t.a = Vector3d(Uniform(0.05, 0.95), Uniform(0.05, 0.95), Uniform(0.05, 0.95));
    t.b = Vector3d(Uniform(0.05, 0.95), Uniform(0.05, 0.95), Uniform(0.05, 0.95));
    t.checker = Uniform(0, 1) < 0.3;
    t.checker_scale = Uniform(1.5, 4);
    for (int k = 0; k < 3; ++k) {
      t.frequencies.row(k) = Vector3d(Uniform(-6, 6), Uniform(-6, 6), Uniform(-6, 6)).transpose();
      t.phases(k) = Uniform(0, 2 * M_PI);
    }
    return t;
  }

  Eigen::Matrix3d RandomRotation() {
    return (Eigen::AngleAxisd(Uniform(0, 2 * M_PI), Vector3d::UnitZ()) * Eigen::AngleAxisd(Uniform(-0.6, 0.6), Vector3d::UnitX()))
        .toRotationMatrix();
  }

  // Objects inside a ball of `radius` around `centre`.
  void AddObjects(std::vector<Primitive>* prims, const Vector3d& centre, double radius, int count) {
    for (int i = 0; i < count; ++i) {
      Primitive p;
      p.shape = Uniform(0, 1) < 0.5 ? Shape::kSphere : Shape::kBox;
      const double s = radius * Uniform(0.15, 0.4);
      p.centre = centre + Vector3d(Uniform(-1, 1), Uniform(-1, 1), Uniform(-1, 1)) * (radius - s);
      p.size = p.shape == Shape::kSphere ? Vector3d(s, s, s) : Vector3d(s * Uniform(0.5, 1), s * Uniform(0.5, 1), s * Uniform(0.5, 1));
      p.world_from_local = RandomRotation();
      p.texture = RandomTexture();
      prims->push_back(p);
    }
  }

  // An assembly of parts inside the unit ball, the way built objects are made: pieces in one
  // frame (a random turn about z), each set against a face of one placed before it; nearly half
  // are thin (plates, rods, pins: 0.03-0.1 across, in an object about 2 across), a third of all
  // are cylinders; colours from a few flat paints with little texture, half of the parts glossy.
  void AddAssembly(std::vector<Primitive>* prims, int count) {
    const Eigen::Matrix3d frame = Eigen::AngleAxisd(Uniform(0, 2 * M_PI), Vector3d::UnitZ()).toRotationMatrix();
    std::vector<Texture> paints(Int(2, 4));
    for (Texture& t : paints) {
      t = RandomTexture();
      t.b = (t.a + Vector3d(Uniform(-0.1, 0.1), Uniform(-0.1, 0.1), Uniform(-0.1, 0.1))).cwiseMax(0.02).cwiseMin(0.98);
    }
    // A part's half extents along the frame's axes.
    auto extent_in_frame = [&frame](const Primitive& p) {
      const Vector3d half(p.size.x(), p.shape == Shape::kCylinder ? p.size.x() : p.size.y(), p.size.z());
      return Vector3d((frame.transpose() * p.world_from_local).cwiseAbs() * half);
    };
    const size_t first = prims->size();
    for (int tries = 0; static_cast<int>(prims->size() - first) < count && tries < 50 * count; ++tries) {
      Primitive p;
      const double kind = Uniform(0, 1);
      const double thin = Uniform(0.015, 0.05), long_side = Uniform(0.2, 0.7), side = Uniform(0.08, 0.35);
      p.shape = kind < 0.3 ? Shape::kCylinder : Shape::kBox;
      if (kind < 0.15) p.size = Vector3d(thin, thin, long_side);                 // pin
      else if (kind < 0.3) p.size = Vector3d(side, side, Uniform(0.03, 0.3));    // disc or drum
      else if (kind < 0.45) p.size = Vector3d(thin, thin, long_side);            // rod
      else if (kind < 0.6) p.size = Vector3d(side, Uniform(0.08, 0.35), thin);   // plate
      else p.size = Vector3d(side, Uniform(0.08, 0.35), Uniform(0.05, 0.3));     // block
      // A quarter turn about a random axis puts the long or thin side along any of the frame's axes.
      const int axis = Int(0, 2);
      p.world_from_local = frame * Eigen::AngleAxisd(axis == 2 ? 0 : M_PI / 2, axis == 0 ? Vector3d::UnitX() : Vector3d::UnitY()).toRotationMatrix();
      const Vector3d extent = extent_in_frame(p);
      if (prims->size() == first) {
        p.centre = frame * Vector3d(0, 0, Uniform(-0.4, 0));
      } else {
        // Against a face of an earlier part (its extent in the frame), shifted along that face.
        const Primitive& base = (*prims)[Int(static_cast<int>(first), static_cast<int>(prims->size()) - 1)];
        const Vector3d base_extent = extent_in_frame(base);
        const int face = Int(0, 2);
        const double sign = Uniform(0, 1) < 0.5 ? -1 : 1;
        Vector3d offset;
        for (int k = 0; k < 3; ++k) offset(k) = k == face ? sign * (base_extent(k) + extent(k)) : Uniform(-1, 1) * base_extent(k);
        p.centre = base.centre + frame * offset;
      }
      if ((frame.transpose() * p.centre).cwiseAbs().maxCoeff() + extent.maxCoeff() > 0.95) continue;  // keep it inside the ball
      p.texture = paints[Int(0, static_cast<int>(paints.size()) - 1)];
      if (Uniform(0, 1) < 0.5) p.specular = Uniform(0.2, 0.8), p.shininess = std::exp(Uniform(std::log(10.0), std::log(200.0)));
      prims->push_back(p);
    }
  }

 private:
  std::mt19937 rng_;
};

struct Light {
  Vector3d direction;  // towards the light
  double ambient;
  bool shadows = false;  // parts block the light: a point that cannot see it keeps the ambient term alone
};

// Whether the ray from a surface point towards the light meets a part (the point lifted off its
// surface along the normal, so that it does not meet itself).
bool InShadow(const std::vector<Primitive>& prims, const Light& light, const Hit& hit) {
  const Vector3d origin = hit.point + 1e-4 * hit.normal;
  Hit blocker;
  for (const Primitive& p : prims) {
    Intersect(p, origin, light.direction, &blocker);
    if (blocker.primitive) return true;
  }
  return false;
}

// Renders RGB and alpha (2 x 2 supersampled) and depth along the optical axis (at the pixel
// centre; 0 where the ray hits nothing) for one camera.
void Render(const std::vector<Primitive>& prims, const Light& light, const Camera& camera, const Rigid3& pose, cv::Mat* rgba, cv::Mat* depth) {
  *rgba = cv::Mat(camera.height, camera.width, CV_32FC4);
  *depth = cv::Mat(camera.height, camera.width, CV_64F);
  const Eigen::Matrix3d world_from_cam = pose.rotation.transpose();
  auto trace = [&](double u, double v, Hit* hit) {
    const Vector3d d = (world_from_cam * camera.Unproject({u, v})).normalized();
    for (const Primitive& p : prims) Intersect(p, pose.centre, d, hit);
  };
  for (int y = 0; y < camera.height; ++y)
    for (int x = 0; x < camera.width; ++x) {
      Eigen::Vector4d sum = Eigen::Vector4d::Zero();
      for (double du : {0.25, 0.75})
        for (double dv : {0.25, 0.75}) {
          Hit hit;
          trace(x + du, y + dv, &hit);
          if (!hit.primitive) {
            sum += Eigen::Vector4d(1, 1, 1, 0);
            continue;
          }
          const Primitive& p = *hit.primitive;
          const Vector3d albedo = p.texture.At(hit.point);
          double lambert = hit.normal.dot(light.direction);
          if (lambert > 0 && light.shadows && InShadow(prims, light, hit)) lambert = 0;  // no diffuse light, no highlight
          const double shade = light.ambient + (1 - light.ambient) * std::max(0.0, lambert);
          Vector3d c = albedo * shade;
          if (p.specular > 0 && lambert > 0) {
            const Vector3d half = (light.direction - (hit.point - pose.centre).normalized()).normalized();
            c += Vector3d::Constant(p.specular * std::pow(std::max(0.0, hit.normal.dot(half)), p.shininess));
          }
          c = c.cwiseMin(1.0);
          sum += Eigen::Vector4d(c.x(), c.y(), c.z(), 1);
        }
      sum /= 4;
      rgba->at<cv::Vec4f>(y, x) = {static_cast<float>(sum(0)), static_cast<float>(sum(1)), static_cast<float>(sum(2)), static_cast<float>(sum(3))};
      Hit centre;
      trace(x + 0.5, y + 0.5, &centre);
      depth->at<double>(y, x) = centre.primitive ? (pose * centre.point).z() : 0;
    }
}

}  // namespace

GeneratedSceneWriter::GeneratedSceneWriter(fs::path dir, bool forward, const Camera& camera, double camera_angle_x)
    : dir_(std::move(dir)), forward_(forward), camera_(camera), camera_angle_x_(camera_angle_x) {}

void GeneratedSceneWriter::Add(const cv::Mat& rgb, const cv::Mat& alpha, const cv::Mat& depth, const Rigid3& pose) {
  const int i = views_++;
  char name[32];
  if (forward_) {
    std::snprintf(name, sizeof(name), "view_%03d.png", i);
    fs::create_directories(dir_ / "images");
    SaveImageRgb(dir_ / "images" / name, rgb);
    cv::Mat depth64;
    depth.convertTo(depth64, CV_64F);
    std::vector<double> depths;
    for (int y = 0; y < depth64.rows; ++y)
      for (int x = 0; x < depth64.cols; ++x)
        if (depth64.at<double>(y, x) > 0) depths.push_back(depth64.at<double>(y, x));
    if (depths.empty()) throw Error(Msg() << "generated view " << i << " sees nothing: LLFF bounds need depths");
    std::sort(depths.begin(), depths.end());
    // LLFF's bounds: the 0.1 and 99.9 percentiles of the depths this view sees.
    rows_.push_back({LlffFromCamera(camera_, pose), depths[depths.size() / 1000], depths[depths.size() * 999 / 1000]});
  } else {
    const bool test = i % 8 == 0;
    std::snprintf(name, sizeof(name), "r_%d", i);
    const fs::path dir = dir_ / (test ? "test" : "train");
    fs::create_directories(dir);
    cv::Mat a = alpha.empty() ? cv::Mat(rgb.size(), CV_32F, cv::Scalar(1)) : alpha;
    std::vector<cv::Mat> channels;
    cv::split(rgb, channels);
    cv::Mat bgra;
    cv::merge(std::vector<cv::Mat>{channels[2], channels[1], channels[0], a}, bgra);
    bgra.convertTo(bgra, CV_8UC4, 255.0);
    std::vector<uchar> png;
    cv::imencode(".png", bgra, png);
    WriteFileAtomic(dir / (std::string(name) + ".png"), std::string(png.begin(), png.end()));
    const Eigen::Matrix4d m = OpenGlCamToWorld(pose);
    nlohmann::json matrix = nlohmann::json::array();
    for (int r = 0; r < 4; ++r) matrix.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
    (test ? frames_test_ : frames_train_).push_back({{"file_path", std::string("./") + (test ? "test/" : "train/") + name}, {"transform_matrix", matrix}});
  }
}

void GeneratedSceneWriter::Finish() {
  if (forward_) {
    WritePosesBounds(rows_, dir_ / "poses_bounds.npy");
  } else {
    WriteFileAtomic(dir_ / "transforms_train.json", nlohmann::json{{"camera_angle_x", camera_angle_x_}, {"frames", frames_train_}}.dump(2));
    WriteFileAtomic(dir_ / "transforms_test.json", nlohmann::json{{"camera_angle_x", camera_angle_x_}, {"frames", frames_test_}}.dump(2));
  }
}

FurnitureOptions SynthOptions::Furniture() const {
  FurnitureOptions f;
  f.source = catalogues;
  f.kind = kind.empty() ? "object" : kind;
  f.out = out;
  f.count = count;
  f.first = first;
  f.seed = seed;
  f.views = views;
  f.width = width;
  f.height = height;
  f.background = background;
  f.jobs = jobs;
  return f;
}

void SynthOptions::Check() const {
  if (source == "furniture") {
    if (baseline != 1) throw Error("--baseline applies to --source procedural only");
    if (shadows) throw Error("--shadows applies to --source procedural only");
    Furniture().Check();
    return;
  }
  if (source != "procedural") throw Error(Msg() << "--source must be procedural or furniture, got '" << source << "'");
  if (count != 0) throw Error("--count applies to --source furniture only (procedural writes one scene)");
  if (first != 0) throw Error("--first applies to --source furniture only");
  if (!kind.empty() && kind != "forward" && kind != "object" && kind != "assembly")
    throw Error(Msg() << "--kind must be forward, object or assembly, got '" << kind << "'");
  if (out.empty()) throw Error("missing --out");
  if (views < 0 || (views > 0 && views < 3)) throw Error("--views must be at least 3 (or 0 for the default)");
  if (!(baseline > 0) || baseline > 20) throw Error("--baseline must be in (0, 20]");
  if (width < 0 || height < 0 || (width > 0 && width < 16) || (height > 0 && height < 16)) throw Error("--width/--height must be >= 16");
}

int Synthesize(const SynthOptions& o) {
  const fs::path out = o.out;
  if (fs::exists(out / "poses_bounds.npy") || fs::exists(out / "transforms_train.json"))
    throw Error(Msg() << out.string() << ": already holds a scene; choose another --out");
  // forward and object draw from seeds 2s and 2s + 1; assembly from a range of its own.
  SceneBuilder rng(o.kind == "assembly" ? static_cast<int>((1u << 30) + static_cast<unsigned>(o.seed)) : o.seed * 2 + (o.kind == "object" ? 1 : 0));
  const bool forward = o.kind != "object" && o.kind != "assembly";
  const int n = o.views > 0 ? o.views : forward ? 20 : 40;
  Camera camera;
  camera.width = o.width > 0 ? o.width : forward ? 252 : 200;
  camera.height = o.height > 0 ? o.height : forward ? 189 : 200;
  const double fov_x = rng.Uniform(0.6, 0.9);  // radians, around NeRF-synthetic's 0.69
  camera.fx = camera.fy = 0.5 * camera.width / std::tan(0.5 * fov_x);
  camera.cx = 0.5 * camera.width;
  camera.cy = 0.5 * camera.height;
  Light light{Vector3d(rng.Uniform(-1, 1), rng.Uniform(-1, -0.3), rng.Uniform(-1, 0.2)).normalized(), rng.Uniform(0.3, 0.6), o.shadows};

  std::vector<Primitive> prims;
  std::vector<Rigid3> poses;
  if (forward) {
    // World: cameras near the origin looking along +z (y down), objects 3-6 ahead, a wall behind
    // them and a floor below, so that every ray hits something.
    const double depth = rng.Uniform(4, 6);
    // Light from the cameras' side (-z) and from above (-y), so that the faces seen are lit.
    light.direction = Vector3d(rng.Uniform(-1, 1), rng.Uniform(-1, -0.3), rng.Uniform(-1.5, -0.5)).normalized();
    rng.AddObjects(&prims, Vector3d(0, 0, depth), rng.Uniform(1.2, 1.8), rng.Int(4, 8));
    Primitive wall;
    wall.shape = Shape::kPlane;
    wall.centre = Vector3d(0, 0, depth + rng.Uniform(2, 4));
    wall.texture = rng.RandomTexture();
    Primitive floor = wall;
    floor.centre = Vector3d(0, rng.Uniform(1.5, 2.5), 0);
    floor.world_from_local = Eigen::AngleAxisd(M_PI / 2, Vector3d::UnitX()).toRotationMatrix();
    floor.texture = rng.RandomTexture();
    prims.push_back(wall);
    prims.push_back(floor);
    const int columns = static_cast<int>(std::ceil(std::sqrt(n * 4.0 / 3)));
    const double spacing = rng.Uniform(0.08, 0.15) * depth / 4 * o.baseline;
    for (int i = 0; i < n; ++i) {
      const Vector3d c((i % columns - 0.5 * (columns - 1)) * spacing + rng.Uniform(-0.2, 0.2) * spacing,
                       (i / columns - 0.5 * (n / columns)) * spacing + rng.Uniform(-0.2, 0.2) * spacing, rng.Uniform(-0.1, 0.1) * spacing);
      poses.push_back(LookAt(c, Vector3d(rng.Uniform(-0.05, 0.05), rng.Uniform(-0.05, 0.05), 1) * depth, Vector3d(0, -1, 0)));
    }
  } else {
    // Objects inside the unit ball at the origin (z up, as in the Blender scenes); views on the upper hemisphere.
    if (o.kind == "assembly") {
      rng.AddAssembly(&prims, rng.Int(12, 30));
      light.direction = Vector3d(rng.Uniform(-1, 1), rng.Uniform(-1, 1), rng.Uniform(0.3, 1.5)).normalized();  // from above
    } else {
      rng.AddObjects(&prims, Vector3d::Zero(), 1.0, rng.Int(3, 6));
    }
    for (int i = 0; i < n; ++i) {
      const double azimuth = rng.Uniform(0, 2 * M_PI), elevation = std::asin(rng.Uniform(0.05, 0.95)), radius = rng.Uniform(3.5, 4.5);
      const Vector3d c = radius * Vector3d(std::cos(elevation) * std::cos(azimuth), std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
      poses.push_back(LookAt(c, Vector3d::Zero(), Vector3d(0, 0, 1)));
    }
  }

  fs::create_directories(out);
  const StagedDirectory staged(out / "scene");
  GeneratedSceneWriter writer(staged.path(), forward, camera, fov_x);
  for (int i = 0; i < n; ++i) {
    cv::Mat rgba, depth;
    Render(prims, light, camera, poses[i], &rgba, &depth);
    std::vector<cv::Mat> channels;
    cv::split(rgba, channels);
    cv::Mat rgb;
    cv::merge(std::vector<cv::Mat>{channels[0], channels[1], channels[2]}, rgb);
    writer.Add(rgb, forward ? cv::Mat() : channels[3], depth, poses[i]);
  }
  writer.Finish();
  // Move the finished scene's entries into `out`.
  for (const auto& entry : fs::directory_iterator(staged.path())) fs::rename(entry.path(), out / entry.path().filename());
  return n;
}

}  // namespace sparsenvs
