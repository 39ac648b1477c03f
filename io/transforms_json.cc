#include "io/transforms_json.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <system_error>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/image_io.h"
#include "io/json_file.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;
namespace {

double Number(const json& j, const char* key, const std::string& where) {
  if (!j.is_object() || !j.contains(key)) throw Error(Msg() << where << ": missing field '" << key << "'");
  const json& v = j.at(key);
  if (!v.is_number()) throw Error(Msg() << where << ": field '" << key << "' is not a number");
  const double x = v.get<double>();
  if (!std::isfinite(x)) throw Error(Msg() << where << ": field '" << key << "' is not finite");
  return x;
}

double NumberOr(const json& j, const char* key, double fallback, const std::string& where) {
  return j.is_object() && j.contains(key) ? Number(j, key, where) : fallback;
}

// A rigid 4x4 (or 3x4) under `key`: a frame's transform_matrix, or the file's applied_transform.
Eigen::Matrix4d Matrix4(const json& frame, const std::string& where, const char* key = "transform_matrix") {
  if (!frame.contains(key)) throw Error(Msg() << where << ": missing field '" << key << "'");
  const json& m = frame.at(key);
  if (!m.is_array() || m.size() < 3 || m.size() > 4) throw Error(Msg() << where << ": " << key << " must be a 4x4 (or 3x4) list of numbers");
  Eigen::Matrix4d out = Eigen::Matrix4d::Identity();
  for (size_t r = 0; r < m.size(); ++r) {
    if (!m[r].is_array() || m[r].size() != 4) throw Error(Msg() << where << ": " << key << " row " << r << " does not have 4 numbers");
    for (int c = 0; c < 4; ++c) {
      if (!m[r][c].is_number()) throw Error(Msg() << where << ": " << key << "[" << r << "][" << c << "] is not a number");
      out(r, c) = m[r][c].get<double>();
    }
  }
  if (!out.allFinite()) throw Error(Msg() << where << ": " << key << " has NaN or Inf");
  const Eigen::Matrix3d r = out.topLeftCorner<3, 3>();
  const double error = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (error > 1e-3 || r.determinant() < 0)
    throw Error(Msg() << where << ": " << key << " is not a rigid transform (orthonormality error " << error << ")");
  return out;
}

const json& Frames(const json& j, const std::string& where) {
  if (!j.is_object() || !j.contains("frames") || !j.at("frames").is_array() || j.at("frames").empty())
    throw Error(Msg() << where << ": missing or empty 'frames' list");
  return j.at("frames");
}

// A frame's file_path; written with '\\' (files made on Windows), read with '/'.
std::string FilePath(const json& frame, const std::string& where) {
  if (!frame.is_object() || !frame.contains("file_path") || !frame.at("file_path").is_string())
    throw Error(Msg() << where << ": missing field 'file_path'");
  std::string path = frame.at("file_path").get<std::string>();
  std::replace(path.begin(), path.end(), '\\', '/');
  return path;
}

// The lens the file describes: the pinhole with radial and tangential distortion that the workspace
// models (COLMAP's OPENCV, or less), or, where the caller undistorts it, OpenCV's fisheye model
// (nerfstudio's OPENCV_FISHEYE; instant-ngp's is_fisheye, which its COLMAP converter writes for
// COLMAP's fisheye models, all of them this model with k1..k4). Anything else would be undistorted
// with the wrong formula, and terms beyond a model's would be dropped: refused. Returns whether the
// lens is a fisheye.
bool CheckLens(const json& frame, const json& file, const std::string& where, FisheyeLens fisheye) {
  bool is_fisheye = false;
  for (const json* j : {&file, &frame}) {  // the frame's own keys last: they override the file's
    if (!j->is_object()) continue;
    if (j->contains("camera_model")) {
      const json& model = j->at("camera_model");
      if (!model.is_string()) throw Error(Msg() << where << ": field 'camera_model' is not a string");
      const std::string name = model.get<std::string>();
      is_fisheye = name == "OPENCV_FISHEYE";
      if (!is_fisheye && name != "OPENCV" && name != "PINHOLE" && name != "SIMPLE_PINHOLE" && name != "SIMPLE_RADIAL" && name != "RADIAL")
        throw Error(Msg() << where << ": camera_model '" << name
                          << "' is not read (a pinhole with k1 k2 p1 p2 is: OPENCV, PINHOLE; and OPENCV_FISHEYE on import); undistort the images to a pinhole first");
    }
    if (j->contains("is_fisheye")) {
      const json& flag = j->at("is_fisheye");
      if (!flag.is_boolean()) throw Error(Msg() << where << ": field 'is_fisheye' is not true or false");
      if (flag.get<bool>()) is_fisheye = true;
    }
  }
  if (is_fisheye && fisheye == FisheyeLens::kRefuse)
    throw Error(Msg() << where << ": a fisheye camera is not read here (import-transforms undistorts one); undistort the images to a pinhole first");
  for (const json* j : {&frame, &file}) {
    if (!j->is_object()) continue;
    const std::vector<const char*> beyond = is_fisheye ? std::vector<const char*>{"k5", "k6"} : std::vector<const char*>{"k3", "k4", "k5", "k6"};
    for (const char* key : beyond)
      if (NumberOr(*j, key, 0, where) != 0)
        throw Error(Msg() << where << ": field '" << key << "' is not zero: distortion beyond k1, k2, p1, p2 (k1..k4 for a fisheye) is not modelled; undistort the images first");
    if (is_fisheye)
      for (const char* key : {"p1", "p2"})
        if (NumberOr(*j, key, 0, where) != 0)
          throw Error(Msg() << where << ": field '" << key << "' is not zero: a fisheye lens has no tangential terms in OpenCV's model");
  }
  return is_fisheye;
}

// NeRF-synthetic file paths omit the extension ("./train/r_0").
// Whether `p` is a file; a path the system cannot look up (a name too long, say) is none, not a
// filesystem_error out of the reader (a fuzzer finding).
bool IsFile(const fs::path& p) {
  std::error_code ignored;
  return fs::is_regular_file(p, ignored);
}

fs::path ResolveImage(const fs::path& base, const std::string& file_path, const std::string& where) {
  const fs::path p = base / file_path;
  if (IsFile(p)) return p.lexically_normal();
  for (const char* ext : {".png", ".jpg", ".jpeg", ".JPG", ".PNG"}) {
    fs::path with_ext = p;
    with_ext += ext;
    if (IsFile(with_ext)) return with_ext.lexically_normal();
  }
  throw Error(Msg() << where << ": image '" << file_path << "' not found in " << base.string());
}

}  // namespace

Scene LoadBlenderScene(const fs::path& dir, int resolution, ImageCheck check) {
  if (resolution < 8) throw Error(Msg() << dir.string() << ": resolution must be >= 8, got " << resolution);
  const fs::path train = dir / "transforms_train.json";
  if (!fs::exists(train)) throw Error(Msg() << dir.string() << ": not a Blender scene (no transforms_train.json)");
  Scene scene;
  scene.kind = SceneKind::kObject;
  scene.background = std::array<float, 3>{1, 1, 1};  // LoadImageRgb composites RGBA over white
  for (const char* split : {"train", "val", "test"}) {
    const fs::path file = dir / (std::string("transforms_") + split + ".json");
    if (!fs::exists(file)) continue;
    const json j = ReadJsonFile(file);
    const double angle = Number(j, "camera_angle_x", file.string());
    if (angle <= 0 || angle >= M_PI) throw Error(Msg() << file.string() << ": camera_angle_x " << angle << " is not in (0, pi)");
    const json& frames = Frames(j, file.string());
    for (size_t i = 0; i < frames.size(); ++i) {
      const std::string where = file.string() + ": frames[" + std::to_string(i) + "]";
      SceneView view;
      view.source_image = ResolveImage(dir, FilePath(frames[i], where), where);
      view.name = std::string(split) + "_" + view.source_image.stem().string() + ".png";
      view.split = split;
      const cv::Size size = ReadImageSize(view.source_image, check);
      view.source_camera = CameraFromFieldOfView(size.width, size.height, angle);
      const int height = static_cast<int>(std::lround(static_cast<double>(resolution) * size.height / size.width));
      view.camera = view.source_camera.Scaled(resolution, height);
      view.cam_from_world = RigidFromOpenGlCamToWorld(Matrix4(frames[i], where));
      view.near = 2.0;
      view.far = 6.0;
      scene.views.push_back(view);
    }
  }
  ValidateScene(scene, dir.string());
  return scene;
}

Scene LoadTransformsScene(const fs::path& file, ImageCheck check, MissingImages missing, FisheyeLens fisheye) {
  const json j = ReadJsonFile(file);
  const std::string origin = file.string();
  const json& frames = Frames(j, origin);
  const fs::path base = file.parent_path();
  Scene scene;
  size_t skipped = 0;
  std::string first_missing;
  for (size_t i = 0; i < frames.size(); ++i) {
    const json& frame = frames[i];
    const std::string where = origin + ": frames[" + std::to_string(i) + "]";
    const bool is_fisheye = CheckLens(frame, j, where, fisheye);
    SceneView view;
    try {
      view.source_image = ResolveImage(base, FilePath(frame, where), where);
    } catch (const Error&) {
      // instant-ngp lists frames whose images a scene folder may not hold, and trains on the others.
      // A path that exists (a folder, say) is not a missing image.
      std::error_code unknown;  // a path that cannot be looked up counts as missing
      if (missing == MissingImages::kRefuse || !frame.is_object() || !frame.contains("file_path") || fs::exists(base / FilePath(frame, where), unknown))
        throw;
      if (skipped++ == 0) first_missing = FilePath(frame, where);
      continue;
    }
    view.name = view.source_image.filename().string();
    const cv::Size size = ReadImageSize(view.source_image, check);
    // Per-frame values override the top-level ones (instant-ngp allows both).
    auto get = [&](const char* key, double fallback) { return NumberOr(frame, key, NumberOr(j, key, fallback, origin), where); };
    Camera& c = view.source_camera;
    c.width = static_cast<int>(std::lround(get("w", size.width)));
    c.height = static_cast<int>(std::lround(get("h", size.height)));
    const double angle_x = get("camera_angle_x", 0);
    double fx = get("fl_x", angle_x > 0 ? 0.5 * c.width / std::tan(0.5 * angle_x) : 0);
    if (fx <= 0) throw Error(Msg() << where << ": no focal length (fl_x or camera_angle_x)");
    const double angle_y = get("camera_angle_y", 0);
    c.fx = fx;
    c.fy = get("fl_y", angle_y > 0 ? 0.5 * c.height / std::tan(0.5 * angle_y) : fx);
    c.cx = get("cx", 0.5 * c.width);
    c.cy = get("cy", 0.5 * c.height);
    if (is_fisheye) {
      // The image becomes the pinhole of the same focal and centre (a PNG: written, not copied).
      view.fisheye = std::array<double, 4>{get("k1", 0), get("k2", 0), get("k3", 0), get("k4", 0)};
      view.name = view.source_image.stem().string() + ".png";
    } else {
      c.distortion = {get("k1", 0), get("k2", 0), get("p1", 0), get("p2", 0)};
    }
    if (c.width < 1 || c.height < 1) throw Error(Msg() << where << ": image size w=" << c.width << " h=" << c.height << " is not positive");
    // A shrunk copy of the images keeps the aspect ratio within a pixel; anything else is a mismatch.
    if (std::abs(static_cast<double>(size.width) / size.height - static_cast<double>(c.width) / c.height) > 2.0 / size.height)
      throw Error(Msg() << view.source_image.string() << ": image is " << size.width << "x" << size.height
                        << " but the transforms file describes " << c.width << "x" << c.height);
    view.camera = c.Scaled(size.width, size.height);
    view.cam_from_world = RigidFromOpenGlCamToWorld(Matrix4(frame, where));
    scene.views.push_back(view);
  }
  if (scene.views.empty())
    throw Error(Msg() << origin << ": none of its " << frames.size() << " frames has its image in " << base.string() << " (the first: "
                      << first_missing << ")");
  if (skipped > 0)
    std::fprintf(stderr, "notice: %s: skipped %zu of %zu frames whose image is missing (the first: %s)\n", origin.c_str(), skipped,
                 frames.size(), first_missing.c_str());
  std::sort(scene.views.begin(), scene.views.end(), [](const SceneView& a, const SceneView& b) { return a.name < b.name; });
  for (size_t i = 0; i < scene.views.size(); ++i) scene.views[i].split = i % 8 == 0 ? "test" : "train";
  SetBoundsFromCameraGeometry(&scene.views);
  scene.kind = ClassifySceneKind(scene.views);
  ValidateScene(scene, origin);
  return scene;
}

json TransformsJsonFromScene(const Scene& scene, const std::string& image_prefix) {
  json frames = json::array();
  for (const SceneView& v : scene.views) {
    const Camera& c = v.camera;
    const Eigen::Matrix4d m = OpenGlCamToWorld(v.cam_from_world);
    json matrix = json::array();
    for (int r = 0; r < 4; ++r) matrix.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
    frames.push_back({{"file_path", image_prefix + v.name}, {"transform_matrix", matrix},
                      {"fl_x", c.fx}, {"fl_y", c.fy}, {"cx", c.cx}, {"cy", c.cy}, {"w", c.width}, {"h", c.height},
                      {"k1", c.distortion[0]}, {"k2", c.distortion[1]}, {"p1", c.distortion[2]}, {"p2", c.distortion[3]},
                      {"near", v.near}, {"far", v.far}, {"split", v.split}});
  }
  const Camera& first = scene.views.front().camera;
  return {{"camera_model", first.has_distortion() ? "OPENCV" : "PINHOLE"},
          {"fl_x", first.fx}, {"fl_y", first.fy}, {"cx", first.cx}, {"cy", first.cy},
          {"w", first.width}, {"h", first.height},
          {"k1", first.distortion[0]}, {"k2", first.distortion[1]}, {"p1", first.distortion[2]}, {"p2", first.distortion[3]},
          {"frames", frames}};
}

namespace {

// A 4x4 given as 16 numbers row-major or as 4 rows of 4 (camera_path.json's camera_to_world).
Eigen::Matrix4d FlatOrNestedMatrix(const json& entry, const char* key, const std::string& where) {
  if (!entry.contains(key)) throw Error(Msg() << where << ": missing field '" << key << "'");
  const json& m = entry.at(key);
  if (m.is_array() && m.size() == 16) {
    json nested = json::array();
    for (int r = 0; r < 4; ++r) nested.push_back(json{m[4 * r], m[4 * r + 1], m[4 * r + 2], m[4 * r + 3]});
    return Matrix4(json{{"transform_matrix", nested}}, where + ": " + key);
  }
  if (m.is_array() && m.size() == 4) return Matrix4(json{{"transform_matrix", m}}, where + ": " + key);
  throw Error(Msg() << where << ": field '" << key << "' must be 16 numbers (row-major) or a 4x4 list");
}

int Side(double v, const char* key, int max_side, const std::string& where) {
  if (!(v >= 1) || v != std::floor(v)) throw Error(Msg() << where << ": field '" << key << "' must be a positive whole number, got " << v);
  if (v > max_side) throw Error(Msg() << where << ": field '" << key << "' is " << v << " pixels, above the limit of " << max_side);
  return static_cast<int>(v);
}

std::string FrameName(size_t i) {
  std::string name = std::to_string(i);
  return std::string(name.size() < 4 ? 4 - name.size() : 0, '0') + name;
}

std::vector<CameraFrame> TransformsFrames(const json& j, const std::string& origin, int max_side) {
  const json& frames = Frames(j, origin);
  std::vector<CameraFrame> out;
  for (size_t i = 0; i < frames.size(); ++i) {
    const json& frame = frames[i];
    const std::string where = origin + ": frames[" + std::to_string(i) + "]";
    if (!frame.is_object()) throw Error(Msg() << where << ": is not an object");
    CheckLens(frame, j, where, FisheyeLens::kRefuse);  // a fisheye render is not made
    auto get = [&](const char* key, double fallback) { return NumberOr(frame, key, NumberOr(j, key, fallback, origin), where); };
    CameraFrame f;
    f.name = FrameName(i);
    Camera& c = f.camera;
    if (get("w", 0) == 0 || get("h", 0) == 0) throw Error(Msg() << where << ": missing field 'w' or 'h' (the image size to render)");
    c.width = Side(get("w", 0), "w", max_side, where);
    c.height = Side(get("h", 0), "h", max_side, where);
    const double angle_x = get("camera_angle_x", 0);
    if (angle_x < 0 || angle_x >= M_PI) throw Error(Msg() << where << ": field 'camera_angle_x' " << angle_x << " is not in (0, pi)");
    c.fx = get("fl_x", angle_x > 0 ? 0.5 * c.width / std::tan(0.5 * angle_x) : 0);
    if (!(c.fx > 0)) throw Error(Msg() << where << ": field 'fl_x' must be positive (or give camera_angle_x)");
    const double angle_y = get("camera_angle_y", 0);
    if (angle_y < 0 || angle_y >= M_PI) throw Error(Msg() << where << ": field 'camera_angle_y' " << angle_y << " is not in (0, pi)");
    c.fy = get("fl_y", angle_y > 0 ? 0.5 * c.height / std::tan(0.5 * angle_y) : c.fx);
    if (!(c.fy > 0)) throw Error(Msg() << where << ": field 'fl_y' must be positive");
    c.cx = get("cx", 0.5 * c.width);
    c.cy = get("cy", 0.5 * c.height);
    c.distortion = {get("k1", 0), get("k2", 0), get("p1", 0), get("p2", 0)};
    f.cam_from_world = RigidFromOpenGlCamToWorld(Matrix4(frame, where));
    f.near = NumberOr(frame, "near", 0, where);
    f.far = NumberOr(frame, "far", 0, where);
    if (f.near != 0 || f.far != 0)
      if (!(f.near > 0 && f.far > f.near)) throw Error(Msg() << where << ": fields 'near' and 'far' must satisfy 0 < near < far");
    out.push_back(f);
  }
  // The file's world is applied_transform x the world its poses came from (nerfstudio's key; our
  // transforms export writes it); the cameras are returned in that original world.
  if (j.contains("applied_transform")) {
    const Eigen::Matrix4d applied = Matrix4(j, origin, "applied_transform");
    const Eigen::Matrix3d r = applied.topLeftCorner<3, 3>();
    const Eigen::Vector3d t = applied.topRightCorner<3, 1>();
    for (CameraFrame& f : out) {
      f.cam_from_world.rotation = f.cam_from_world.rotation * r;
      f.cam_from_world.centre = r.transpose() * (f.cam_from_world.centre - t);
    }
  }
  return out;
}

std::vector<CameraFrame> CameraPathFrames(const json& j, const std::string& origin, int max_side) {
  const json& path = j.at("camera_path");
  if (!path.is_array() || path.empty()) throw Error(Msg() << origin << ": field 'camera_path' must be a non-empty list");
  const int width = Side(Number(j, "render_width", origin), "render_width", max_side, origin);
  const int height = Side(Number(j, "render_height", origin), "render_height", max_side, origin);
  std::vector<CameraFrame> out;
  bool aspect_noticed = false;
  for (size_t i = 0; i < path.size(); ++i) {
    const json& entry = path[i];
    const std::string where = origin + ": camera_path[" + std::to_string(i) + "]";
    if (!entry.is_object()) throw Error(Msg() << where << ": is not an object");
    const double fov = Number(entry, "fov", where);
    if (!(fov > 0 && fov < 180)) throw Error(Msg() << where << ": field 'fov' " << fov << " must be in (0, 180) degrees");
    // nerfstudio's viewer writes its window's aspect; its renderer takes the image's shape from
    // render_width / render_height and the focal from fov, and so does this reader.
    const double aspect = NumberOr(entry, "aspect", static_cast<double>(width) / height, where);
    if (!(aspect > 0)) throw Error(Msg() << where << ": field 'aspect' " << aspect << " is not positive");
    if (std::abs(aspect * height / width - 1) > 0.01 && !aspect_noticed) {
      aspect_noticed = true;
      std::fprintf(stderr,
                   "notice: %s: field 'aspect' %g differs from render_width / render_height = %g (the viewer's window); the frames are "
                   "%dx%d with the focal from 'fov' and render_height, as nerfstudio renders them\n",
                   where.c_str(), aspect, static_cast<double>(width) / height, width, height);
    }
    CameraFrame f;
    f.name = FrameName(i);
    f.camera.width = width;
    f.camera.height = height;
    f.camera.fy = f.camera.fx = 0.5 * height / std::tan(0.5 * fov * M_PI / 180);
    f.camera.cx = 0.5 * width;
    f.camera.cy = 0.5 * height;
    f.cam_from_world = RigidFromOpenGlCamToWorld(FlatOrNestedMatrix(entry, "camera_to_world", where));
    out.push_back(f);
  }
  return out;
}

}  // namespace

FrameRange ParseFrameRange(const std::string& range) {
  // Up to three whole numbers separated by ':', each part possibly empty.
  FrameRange r;
  const size_t first = range.find(':'), second = first == std::string::npos ? first : range.find(':', first + 1);
  const bool form = first != std::string::npos && (second == std::string::npos || range.find(':', second + 1) == std::string::npos);
  if (!form) throw Error(Msg() << "--frames '" << range << "': give A:B or A:B:STEP (STEP at least 1), e.g. 0:148:4");
  const std::string texts[3] = {range.substr(0, first), range.substr(first + 1, second == std::string::npos ? std::string::npos : second - first - 1),
                                second == std::string::npos ? "" : range.substr(second + 1)};
  int64_t* parts[3] = {&r.begin, &r.end, &r.step};
  for (int i = 0; i < 3; ++i) {
    if (texts[i].empty()) continue;
    if (texts[i].size() > 9 || texts[i].find_first_not_of("0123456789") != std::string::npos)
      throw Error(Msg() << "--frames '" << range << "': '" << texts[i] << "' is not a whole number (A:B or A:B:STEP)");
    *parts[i] = std::stoll(texts[i]);
  }
  if (r.step < 1) throw Error(Msg() << "--frames '" << range << "': STEP must be at least 1");
  return r;
}

std::vector<CameraFrame> SelectFrames(const std::vector<CameraFrame>& frames, const std::string& range, const std::string& origin) {
  if (range.empty()) return frames;
  const FrameRange r = ParseFrameRange(range);
  std::vector<CameraFrame> out;
  const int64_t end = std::min<int64_t>(r.end, static_cast<int64_t>(frames.size()));
  for (int64_t i = r.begin; i < end; i += r.step) out.push_back(frames[i]);
  if (out.empty()) throw Error(Msg() << origin << ": --frames " << range << " picks none of its " << frames.size() << " frames");
  return out;
}

std::vector<CameraFrame> ReadCameraFile(const fs::path& file, int max_side) {
  const json j = ReadJsonFile(file);
  const std::string origin = file.string();
  if (!j.is_object()) throw Error(Msg() << origin << ": is not a JSON object");
  if (j.contains("camera_path")) return CameraPathFrames(j, origin, max_side);
  if (j.contains("frames")) return TransformsFrames(j, origin, max_side);
  if (j.contains("format") && j.at("format") == "sparsenvs-cameras") {
    const Scene scene = ReadSceneJson(file);
    std::vector<CameraFrame> out;
    for (size_t i = 0; i < scene.views.size(); ++i) {
      const SceneView& v = scene.views[i];
      if (v.camera.width > max_side || v.camera.height > max_side)
        throw Error(Msg() << origin << ": view " << v.name << " is " << v.camera.width << "x" << v.camera.height << ", above the limit of "
                          << max_side << " pixels");
      out.push_back({FrameName(i), v.camera, v.cam_from_world, v.near, v.far});
    }
    if (out.empty()) throw Error(Msg() << origin << ": has no views");
    return out;
  }
  throw Error(Msg() << origin << ": not a camera file (no 'frames' as in transforms.json, no 'camera_path' as nerfstudio's camera "
                                 "path, not a sparsenvs cameras.json)");
}

}  // namespace sparsenvs
