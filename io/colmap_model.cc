#include "io/colmap_model.h"

#include <cmath>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"

namespace sparsenvs {
namespace fs = std::filesystem;
namespace {

struct ModelInfo {
  int id;
  const char* name;
  int num_params;
};
constexpr ModelInfo kModels[] = {
    {0, "SIMPLE_PINHOLE", 3}, {1, "PINHOLE", 4}, {2, "SIMPLE_RADIAL", 4}, {3, "RADIAL", 5},
    {4, "OPENCV", 8}, {5, "OPENCV_FISHEYE", 8}, {6, "FULL_OPENCV", 12}, {7, "FOV", 5},
    {8, "SIMPLE_RADIAL_FISHEYE", 4}, {9, "RADIAL_FISHEYE", 5}, {10, "THIN_PRISM_FISHEYE", 12},
};

// Bounds-checked little-endian reads from a whole file held in memory.
class BinaryReader {
 public:
  BinaryReader(std::string bytes, std::string name) : bytes_(std::move(bytes)), name_(std::move(name)) {}

  template <typename T>
  T Read(const char* what) {
    if (pos_ + sizeof(T) > bytes_.size())
      throw Error(Msg() << name_ << ": truncated file (ended at byte " << bytes_.size() << " while reading " << what << ")");
    T value;
    std::memcpy(&value, bytes_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return value;
  }
  double ReadFinite(const char* what) {
    const double v = Read<double>(what);
    if (!std::isfinite(v)) throw Error(Msg() << name_ << ": non-finite " << what << " at byte " << pos_ - 8);
    return v;
  }
  std::string ReadString(const char* what) {
    const size_t end = bytes_.find('\0', pos_);
    if (end == std::string::npos) throw Error(Msg() << name_ << ": truncated file (unterminated " << what << ")");
    std::string s = bytes_.substr(pos_, end - pos_);
    pos_ = end + 1;
    return s;
  }
  // A count about to drive a loop: refuse counts the remaining bytes cannot possibly hold.
  uint64_t ReadCount(const char* what, size_t min_bytes_each) {
    const uint64_t n = Read<uint64_t>(what);
    if (min_bytes_each > 0 && n > (bytes_.size() - pos_) / min_bytes_each)
      throw Error(Msg() << name_ << ": " << what << " says " << n << " but the file is too short for that (truncated or corrupt)");
    return n;
  }
  void ExpectEnd() const {
    if (pos_ != bytes_.size())
      throw Error(Msg() << name_ << ": " << bytes_.size() - pos_ << " unexpected trailing bytes (corrupt file?)");
  }
  const std::string& name() const { return name_; }

 private:
  std::string bytes_;
  std::string name_;
  size_t pos_ = 0;
};

template <typename T>
void Put(std::string* out, const T& value) {
  const size_t n = out->size();
  out->resize(n + sizeof(T));
  std::memcpy(&(*out)[n], &value, sizeof(T));
}

void CheckCameraParams(const ColmapCamera& camera, const std::string& name) {
  const int expected = ColmapModelNumParams(camera.model_id);
  if (expected < 0) throw Error(Msg() << name << ": camera " << camera.camera_id << " has unknown model id " << camera.model_id);
  if (static_cast<int>(camera.params.size()) != expected)
    throw Error(Msg() << name << ": camera " << camera.camera_id << " (" << ColmapModelName(camera.model_id) << ") has "
                      << camera.params.size() << " parameters, expected " << expected);
  if (camera.width == 0 || camera.height == 0 || camera.width > 1'000'000 || camera.height > 1'000'000)
    throw Error(Msg() << name << ": camera " << camera.camera_id << " has implausible size " << camera.width << "x" << camera.height);
  for (double p : camera.params)
    if (!std::isfinite(p)) throw Error(Msg() << name << ": camera " << camera.camera_id << " has a non-finite parameter");
}

void CheckConsistency(const ColmapModel& model, const std::string& dir) {
  for (const auto& [id, image] : model.images) {
    if (!model.cameras.count(image.camera_id))
      throw Error(Msg() << dir << ": image " << id << " (" << image.name << ") refers to missing camera " << image.camera_id);
    if (image.qvec.norm() < 1e-12) throw Error(Msg() << dir << ": image " << id << " (" << image.name << ") has a zero quaternion");
    for (size_t k = 0; k < image.point3d_ids.size(); ++k)
      if (image.point3d_ids[k] != kInvalidPoint3DId && !model.points3d.count(image.point3d_ids[k]))
        throw Error(Msg() << dir << ": image " << id << " (" << image.name << ") keypoint " << k << " refers to missing point "
                          << image.point3d_ids[k]);
  }
  for (const auto& [id, point] : model.points3d)
    for (const auto& element : point.track) {
      const auto it = model.images.find(element.image_id);
      if (it == model.images.end())
        throw Error(Msg() << dir << ": point " << id << " has a track element in missing image " << element.image_id);
      if (element.point2d_idx >= it->second.points2d.size())
        throw Error(Msg() << dir << ": point " << id << " refers to keypoint " << element.point2d_idx << " of image "
                          << element.image_id << ", which has only " << it->second.points2d.size());
    }
}

// ---- text parsing helpers: one line at a time, every token checked.
class LineParser {
 public:
  LineParser(const std::string& line, std::string where) : in_(line), where_(std::move(where)) {}
  template <typename T>
  T Next(const char* what) {
    std::string token;
    if (!(in_ >> token)) throw Error(Msg() << where_ << ": missing " << what);
    std::istringstream t(token);
    T value;
    if constexpr (std::is_same_v<T, std::string>) {
      value = token;
    } else {
      if (!(t >> value) || !t.eof()) throw Error(Msg() << where_ << ": bad " << what << " '" << token << "'");
      if constexpr (std::is_floating_point_v<T>)
        if (!std::isfinite(value)) throw Error(Msg() << where_ << ": non-finite " << what);
    }
    return value;
  }
  // Reads a double that COLMAP may spell "nan"/"inf"; those are rejected with a clear message.
  double NextDouble(const char* what) {
    std::string token;
    if (!(in_ >> token)) throw Error(Msg() << where_ << ": missing " << what);
    char* end = nullptr;
    const double value = std::strtod(token.c_str(), &end);
    if (end == token.c_str() || *end != '\0') throw Error(Msg() << where_ << ": bad " << what << " '" << token << "'");
    if (!std::isfinite(value)) throw Error(Msg() << where_ << ": non-finite " << what << " '" << token << "'");
    return value;
  }
  bool AtEnd() {
    in_ >> std::ws;
    return in_.eof();
  }
  void ExpectEnd() {
    if (!AtEnd()) throw Error(Msg() << where_ << ": unexpected extra values");
  }
  std::string Rest() {
    std::string rest;
    std::getline(in_ >> std::ws, rest);
    return rest;
  }

 private:
  std::istringstream in_;
  std::string where_;
};

// Data lines of a COLMAP text file with their 1-based line numbers (comments dropped).
std::vector<std::pair<int, std::string>> DataLines(const fs::path& path, bool keep_empty) {
  std::istringstream in(ReadFile(path));
  std::vector<std::pair<int, std::string>> lines;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (!line.empty() && line[0] == '#') continue;
    if (line.find_first_not_of(" \t") == std::string::npos && !keep_empty) continue;
    lines.emplace_back(number, line);
  }
  return lines;
}

std::string Where(const fs::path& path, int line) { return path.string() + ":" + std::to_string(line); }

std::ostringstream PreciseStream() {
  std::ostringstream out;
  out << std::setprecision(17);
  return out;
}

}  // namespace

const char* ColmapModelName(int model_id) {
  for (const auto& m : kModels)
    if (m.id == model_id) return m.name;
  return nullptr;
}
int ColmapModelId(const std::string& name) {
  for (const auto& m : kModels)
    if (name == m.name) return m.id;
  return -1;
}
int ColmapModelNumParams(int model_id) {
  for (const auto& m : kModels)
    if (m.id == model_id) return m.num_params;
  return -1;
}

ColmapModel ReadColmapModelBinary(const fs::path& dir) {
  ColmapModel model;
  {
    BinaryReader r(ReadFile(dir / "cameras.bin"), (dir / "cameras.bin").string());
    const uint64_t n = r.ReadCount("camera count", 24);
    for (uint64_t i = 0; i < n; ++i) {
      ColmapCamera c;
      c.camera_id = r.Read<uint32_t>("camera id");
      c.model_id = r.Read<int32_t>("camera model id");
      c.width = r.Read<uint64_t>("camera width");
      c.height = r.Read<uint64_t>("camera height");
      const int np = ColmapModelNumParams(c.model_id);
      if (np < 0) throw Error(Msg() << r.name() << ": camera " << c.camera_id << " has unknown model id " << c.model_id);
      for (int p = 0; p < np; ++p) c.params.push_back(r.ReadFinite("camera parameter"));
      CheckCameraParams(c, r.name());
      if (!model.cameras.emplace(c.camera_id, c).second) throw Error(Msg() << r.name() << ": duplicate camera id " << c.camera_id);
    }
    r.ExpectEnd();
  }
  {
    BinaryReader r(ReadFile(dir / "images.bin"), (dir / "images.bin").string());
    const uint64_t n = r.ReadCount("image count", 64);
    for (uint64_t i = 0; i < n; ++i) {
      ColmapImage im;
      im.image_id = r.Read<uint32_t>("image id");
      for (int k = 0; k < 4; ++k) im.qvec(k) = r.ReadFinite("quaternion");
      for (int k = 0; k < 3; ++k) im.tvec(k) = r.ReadFinite("translation");
      im.camera_id = r.Read<uint32_t>("image camera id");
      im.name = r.ReadString("image name");
      if (im.name.empty()) throw Error(Msg() << r.name() << ": image " << im.image_id << " has an empty name");
      const uint64_t np = r.ReadCount("keypoint count", 24);
      im.points2d.reserve(np);
      im.point3d_ids.reserve(np);
      for (uint64_t k = 0; k < np; ++k) {
        const double x = r.ReadFinite("keypoint x"), y = r.ReadFinite("keypoint y");
        im.points2d.emplace_back(x, y);
        im.point3d_ids.push_back(r.Read<uint64_t>("keypoint point3D id"));
      }
      if (!model.images.emplace(im.image_id, im).second) throw Error(Msg() << r.name() << ": duplicate image id " << im.image_id);
    }
    r.ExpectEnd();
  }
  {
    BinaryReader r(ReadFile(dir / "points3D.bin"), (dir / "points3D.bin").string());
    const uint64_t n = r.ReadCount("point count", 43);
    for (uint64_t i = 0; i < n; ++i) {
      ColmapPoint3D p;
      p.point3d_id = r.Read<uint64_t>("point id");
      for (int k = 0; k < 3; ++k) p.xyz(k) = r.ReadFinite("point coordinate");
      for (int k = 0; k < 3; ++k) p.rgb[k] = r.Read<uint8_t>("point colour");
      p.error = r.Read<double>("point error");
      if (std::isnan(p.error)) throw Error(Msg() << r.name() << ": point " << p.point3d_id << " has a NaN error");
      const uint64_t nt = r.ReadCount("track length", 8);
      for (uint64_t k = 0; k < nt; ++k) {
        ColmapTrackElement e;
        e.image_id = r.Read<uint32_t>("track image id");
        e.point2d_idx = r.Read<uint32_t>("track keypoint index");
        p.track.push_back(e);
      }
      if (!model.points3d.emplace(p.point3d_id, p).second) throw Error(Msg() << r.name() << ": duplicate point id " << p.point3d_id);
    }
    r.ExpectEnd();
  }
  CheckConsistency(model, dir.string());
  return model;
}

ColmapModel ReadColmapModelText(const fs::path& dir) {
  ColmapModel model;
  const fs::path cameras_path = dir / "cameras.txt", images_path = dir / "images.txt", points_path = dir / "points3D.txt";
  for (const auto& [number, line] : DataLines(cameras_path, false)) {
    LineParser p(line, Where(cameras_path, number));
    ColmapCamera c;
    c.camera_id = p.Next<uint32_t>("camera id");
    const std::string model_name = p.Next<std::string>("camera model");
    c.model_id = ColmapModelId(model_name);
    if (c.model_id < 0) throw Error(Msg() << Where(cameras_path, number) << ": unknown camera model '" << model_name << "'");
    c.width = p.Next<uint64_t>("width");
    c.height = p.Next<uint64_t>("height");
    while (!p.AtEnd()) c.params.push_back(p.NextDouble("camera parameter"));
    CheckCameraParams(c, Where(cameras_path, number));
    if (!model.cameras.emplace(c.camera_id, c).second) throw Error(Msg() << Where(cameras_path, number) << ": duplicate camera id");
  }
  // images.txt: two lines per image; the second (keypoints) may be empty, so blank lines are kept,
  // except trailing ones after the last complete pair.
  std::vector<std::pair<int, std::string>> image_lines = DataLines(images_path, true);
  while (image_lines.size() % 2 == 1 && image_lines.back().second.find_first_not_of(" \t") == std::string::npos) image_lines.pop_back();
  if (image_lines.size() % 2 != 0)
    throw Error(Msg() << images_path.string() << ": expected two lines per image, the file ends after an image line");
  for (size_t i = 0; i < image_lines.size(); i += 2) {
    const auto& [number, line] = image_lines[i];
    if (line.find_first_not_of(" \t") == std::string::npos)
      throw Error(Msg() << Where(images_path, number) << ": empty image line");
    LineParser p(line, Where(images_path, number));
    ColmapImage im;
    im.image_id = p.Next<uint32_t>("image id");
    for (int k = 0; k < 4; ++k) im.qvec(k) = p.NextDouble("quaternion");
    for (int k = 0; k < 3; ++k) im.tvec(k) = p.NextDouble("translation");
    im.camera_id = p.Next<uint32_t>("camera id");
    im.name = p.Rest();  // names may contain spaces
    if (im.name.empty()) throw Error(Msg() << Where(images_path, number) << ": missing image name");
    LineParser q(image_lines[i + 1].second, Where(images_path, image_lines[i + 1].first));
    while (!q.AtEnd()) {
      const double x = q.NextDouble("keypoint x"), y = q.NextDouble("keypoint y");
      const int64_t id = q.Next<int64_t>("keypoint point3D id");
      im.points2d.emplace_back(x, y);
      im.point3d_ids.push_back(id < 0 ? kInvalidPoint3DId : static_cast<uint64_t>(id));
    }
    if (!model.images.emplace(im.image_id, im).second) throw Error(Msg() << Where(images_path, number) << ": duplicate image id");
  }
  for (const auto& [number, line] : DataLines(points_path, false)) {
    LineParser p(line, Where(points_path, number));
    ColmapPoint3D pt;
    pt.point3d_id = p.Next<uint64_t>("point id");
    for (int k = 0; k < 3; ++k) pt.xyz(k) = p.NextDouble("point coordinate");
    for (int k = 0; k < 3; ++k) {
      const int v = p.Next<int>("point colour");
      if (v < 0 || v > 255) throw Error(Msg() << Where(points_path, number) << ": colour value " << v << " outside 0..255");
      pt.rgb[k] = static_cast<uint8_t>(v);
    }
    pt.error = p.Next<double>("point error");
    while (!p.AtEnd()) {
      ColmapTrackElement e;
      e.image_id = p.Next<uint32_t>("track image id");
      e.point2d_idx = p.Next<uint32_t>("track keypoint index");
      pt.track.push_back(e);
    }
    if (!model.points3d.emplace(pt.point3d_id, pt).second) throw Error(Msg() << Where(points_path, number) << ": duplicate point id");
  }
  CheckConsistency(model, dir.string());
  return model;
}

ColmapModel ReadColmapModel(const fs::path& dir) {
  if (!fs::is_directory(dir)) throw Error(Msg() << dir.string() << ": not a directory holding a COLMAP model");
  if (fs::exists(dir / "cameras.bin")) return ReadColmapModelBinary(dir);
  if (fs::exists(dir / "cameras.txt")) return ReadColmapModelText(dir);
  throw Error(Msg() << dir.string() << ": no COLMAP model here (neither cameras.bin nor cameras.txt)");
}

void WriteColmapModelBinary(const ColmapModel& model, const fs::path& dir) {
  std::string cameras, images, points;
  Put<uint64_t>(&cameras, model.cameras.size());
  for (const auto& [id, c] : model.cameras) {
    Put<uint32_t>(&cameras, c.camera_id);
    Put<int32_t>(&cameras, c.model_id);
    Put<uint64_t>(&cameras, c.width);
    Put<uint64_t>(&cameras, c.height);
    for (double p : c.params) Put<double>(&cameras, p);
  }
  Put<uint64_t>(&images, model.images.size());
  for (const auto& [id, im] : model.images) {
    Put<uint32_t>(&images, im.image_id);
    for (int k = 0; k < 4; ++k) Put<double>(&images, im.qvec(k));
    for (int k = 0; k < 3; ++k) Put<double>(&images, im.tvec(k));
    Put<uint32_t>(&images, im.camera_id);
    images += im.name;
    images += '\0';
    Put<uint64_t>(&images, im.points2d.size());
    for (size_t k = 0; k < im.points2d.size(); ++k) {
      Put<double>(&images, im.points2d[k].x());
      Put<double>(&images, im.points2d[k].y());
      Put<uint64_t>(&images, im.point3d_ids[k]);
    }
  }
  Put<uint64_t>(&points, model.points3d.size());
  for (const auto& [id, p] : model.points3d) {
    Put<uint64_t>(&points, p.point3d_id);
    for (int k = 0; k < 3; ++k) Put<double>(&points, p.xyz(k));
    for (int k = 0; k < 3; ++k) Put<uint8_t>(&points, p.rgb[k]);
    Put<double>(&points, p.error);
    Put<uint64_t>(&points, p.track.size());
    for (const auto& e : p.track) {
      Put<uint32_t>(&points, e.image_id);
      Put<uint32_t>(&points, e.point2d_idx);
    }
  }
  WriteFileAtomic(dir / "cameras.bin", cameras);
  WriteFileAtomic(dir / "images.bin", images);
  WriteFileAtomic(dir / "points3D.bin", points);
}

void WriteColmapModelText(const ColmapModel& model, const fs::path& dir) {
  auto cameras = PreciseStream();
  cameras << "# Camera list with one line of data per camera:\n"
          << "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
          << "# Number of cameras: " << model.cameras.size() << "\n";
  for (const auto& [id, c] : model.cameras) {
    cameras << c.camera_id << " " << ColmapModelName(c.model_id) << " " << c.width << " " << c.height;
    for (double p : c.params) cameras << " " << p;
    cameras << "\n";
  }
  auto images = PreciseStream();
  size_t observations = 0;
  for (const auto& [id, im] : model.images)
    for (uint64_t pid : im.point3d_ids) observations += pid != kInvalidPoint3DId;
  images << "# Image list with two lines of data per image:\n"
         << "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
         << "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
         << "# Number of images: " << model.images.size() << ", mean observations per image: "
         << (model.images.empty() ? 0.0 : static_cast<double>(observations) / model.images.size()) << "\n";
  for (const auto& [id, im] : model.images) {
    images << im.image_id;
    for (int k = 0; k < 4; ++k) images << " " << im.qvec(k);
    for (int k = 0; k < 3; ++k) images << " " << im.tvec(k);
    images << " " << im.camera_id << " " << im.name << "\n";
    for (size_t k = 0; k < im.points2d.size(); ++k) {
      if (k) images << " ";
      images << im.points2d[k].x() << " " << im.points2d[k].y() << " ";
      if (im.point3d_ids[k] == kInvalidPoint3DId) images << -1;
      else images << im.point3d_ids[k];
    }
    images << "\n";
  }
  auto points = PreciseStream();
  double mean_track = 0;
  for (const auto& [id, p] : model.points3d) mean_track += p.track.size();
  if (!model.points3d.empty()) mean_track /= model.points3d.size();
  points << "# 3D point list with one line of data per point:\n"
         << "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
         << "# Number of points: " << model.points3d.size() << ", mean track length: " << mean_track << "\n";
  for (const auto& [id, p] : model.points3d) {
    points << p.point3d_id;
    for (int k = 0; k < 3; ++k) points << " " << p.xyz(k);
    for (int k = 0; k < 3; ++k) points << " " << static_cast<int>(p.rgb[k]);
    points << " " << p.error;
    for (const auto& e : p.track) points << " " << e.image_id << " " << e.point2d_idx;
    points << "\n";
  }
  WriteFileAtomic(dir / "cameras.txt", cameras.str());
  WriteFileAtomic(dir / "images.txt", images.str());
  WriteFileAtomic(dir / "points3D.txt", points.str());
}

Camera CameraFromColmap(const ColmapCamera& c) {
  Camera camera;
  camera.width = static_cast<int>(c.width);
  camera.height = static_cast<int>(c.height);
  const auto& p = c.params;
  switch (c.model_id) {
    case 0: camera.fx = camera.fy = p[0], camera.cx = p[1], camera.cy = p[2]; break;
    case 1: camera.fx = p[0], camera.fy = p[1], camera.cx = p[2], camera.cy = p[3]; break;
    case 2: camera.fx = camera.fy = p[0], camera.cx = p[1], camera.cy = p[2], camera.distortion[0] = p[3]; break;
    case 3:
      camera.fx = camera.fy = p[0], camera.cx = p[1], camera.cy = p[2];
      camera.distortion[0] = p[3], camera.distortion[1] = p[4];
      break;
    case 4:
      camera.fx = p[0], camera.fy = p[1], camera.cx = p[2], camera.cy = p[3];
      for (int k = 0; k < 4; ++k) camera.distortion[k] = p[4 + k];
      break;
    default:
      throw Error(Msg() << "COLMAP camera " << c.camera_id << " uses model " << ColmapModelName(c.model_id)
                        << ", which sparsenvs does not support; undistort the images (colmap image_undistorter) first");
  }
  return camera;
}

ColmapCamera ColmapFromCamera(const Camera& camera, uint32_t camera_id) {
  ColmapCamera c;
  c.camera_id = camera_id;
  c.width = static_cast<uint64_t>(camera.width);
  c.height = static_cast<uint64_t>(camera.height);
  const auto& d = camera.distortion;
  const bool square = camera.fx == camera.fy;
  if (!camera.has_distortion()) {
    c.model_id = square ? 0 : 1;
    c.params = square ? std::vector<double>{camera.fx, camera.cx, camera.cy}
                      : std::vector<double>{camera.fx, camera.fy, camera.cx, camera.cy};
  } else if (square && d[2] == 0 && d[3] == 0) {
    c.model_id = d[1] == 0 ? 2 : 3;
    c.params = {camera.fx, camera.cx, camera.cy, d[0]};
    if (d[1] != 0) c.params.push_back(d[1]);
  } else {
    c.model_id = 4;
    c.params = {camera.fx, camera.fy, camera.cx, camera.cy, d[0], d[1], d[2], d[3]};
  }
  return c;
}

}  // namespace sparsenvs
