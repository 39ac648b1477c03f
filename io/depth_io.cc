#include "io/depth_io.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/image_io.h"
#include "io/npy.h"

namespace sparsenvs {
namespace fs = std::filesystem;

namespace {
void CheckDepth(const cv::Mat& depth, const fs::path& path) {
  if (depth.type() != CV_32F || depth.empty()) throw Error(Msg() << path.string() << ": depth must be a non-empty one-channel float image");
}
}  // namespace

void WriteDepthPng16(const fs::path& path, const cv::Mat& depth, double units_per_count) {
  CheckDepth(depth, path);
  if (!(units_per_count > 0)) throw Error(Msg() << path.string() << ": units per count must be positive");
  cv::Mat counts(depth.size(), CV_16U);
  for (int r = 0; r < depth.rows; ++r)
    for (int c = 0; c < depth.cols; ++c) {
      const double v = depth.at<float>(r, c) / units_per_count;
      counts.at<uint16_t>(r, c) = std::isfinite(v) && v > 0 ? static_cast<uint16_t>(std::min(65535.0, std::round(v))) : 0;
    }
  std::vector<uchar> bytes;
  if (!cv::imencode(".png", counts, bytes)) throw Error(Msg() << path.string() << ": cannot encode a 16-bit PNG");
  WriteFileAtomic(path, std::string(bytes.begin(), bytes.end()));
}

void WriteDepthNpy(const fs::path& path, const cv::Mat& depth) {
  CheckDepth(depth, path);
  NpyArray a;
  a.dtype = NpyDtype::kFloat32;
  a.shape = {depth.rows, depth.cols};
  a.data.reserve(depth.total());
  for (int r = 0; r < depth.rows; ++r)
    for (int c = 0; c < depth.cols; ++c) a.data.push_back(depth.at<float>(r, c));
  WriteNpy(path, a);
}

void WriteDepthPfm(const fs::path& path, const cv::Mat& depth) {
  CheckDepth(depth, path);
  std::string bytes = "Pf\n" + std::to_string(depth.cols) + " " + std::to_string(depth.rows) + "\n-1\n";
  const size_t header = bytes.size();
  bytes.resize(header + depth.total() * 4);
  for (int r = 0; r < depth.rows; ++r)  // bottom row first
    std::memcpy(&bytes[header + static_cast<size_t>(r) * depth.cols * 4], depth.ptr<float>(depth.rows - 1 - r), depth.cols * 4);
  WriteFileAtomic(path, bytes);
}

cv::Mat ReadDepthFile(const fs::path& path, double units_per_count) {
  const std::string ext = path.extension().string();
  if (ext != ".npy" && ext != ".pfm" && ext != ".png") throw Error(Msg() << path.string() << ": unknown depth file type (png, npy or pfm)");
  if (ext == ".npy") {
    const NpyArray a = ReadNpy(path);
    if (a.shape.size() != 2) throw Error(Msg() << path.string() << ": a depth map has 2 dimensions, this array " << a.shape.size());
    cv::Mat out(static_cast<int>(a.shape[0]), static_cast<int>(a.shape[1]), CV_32F);
    for (int64_t i = 0; i < a.size(); ++i) out.at<float>(static_cast<int>(i / a.shape[1]), static_cast<int>(i % a.shape[1])) = a.data[i];
    return out;
  }
  const std::string bytes = ReadFile(path);
  if (ext == ".pfm") {
    std::istringstream in(bytes);
    std::string magic;
    int width = 0, height = 0;
    double scale = 0;
    in >> magic >> width >> height >> scale;
    if (magic != "Pf" || width < 1 || height < 1 || scale >= 0)
      throw Error(Msg() << path.string() << ": not a little-endian one-channel PFM (\"Pf\", width, height, negative scale)");
    const size_t header = static_cast<size_t>(in.tellg()) + 1;
    if (bytes.size() != header + static_cast<size_t>(width) * height * 4)
      throw Error(Msg() << path.string() << ": holds " << bytes.size() - header << " bytes of data, not "
                        << static_cast<uint64_t>(width) * static_cast<uint64_t>(height) * 4);
    cv::Mat out(height, width, CV_32F);
    for (int r = 0; r < height; ++r) std::memcpy(out.ptr<float>(height - 1 - r), &bytes[header + static_cast<size_t>(r) * width * 4], width * 4);
    return out;
  }
  const cv::Mat counts = DecodeImage(bytes, path, cv::IMREAD_UNCHANGED);
  if (counts.empty() || counts.type() != CV_16U) throw Error(Msg() << path.string() << ": not a one-channel 16-bit PNG");
  cv::Mat out;
  counts.convertTo(out, CV_32F, units_per_count);
  return out;
}

void WritePly(const fs::path& path, const PointCloud& cloud) {
  if (cloud.points.size() != cloud.colours.size()) throw Error(Msg() << path.string() << ": points and colours differ in number");
  std::string bytes = "ply\nformat binary_little_endian 1.0\ncomment written by sparsenvs\nelement vertex " +
                      std::to_string(cloud.points.size()) +
                      "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
                      "end_header\n";
  const size_t header = bytes.size();
  bytes.resize(header + cloud.points.size() * 15);
  for (size_t i = 0; i < cloud.points.size(); ++i) {
    std::memcpy(&bytes[header + 15 * i], cloud.points[i].data(), 12);
    std::memcpy(&bytes[header + 15 * i + 12], cloud.colours[i].data(), 3);
  }
  WriteFileAtomic(path, bytes);
}

PointCloud ReadPly(const fs::path& path) {
  const std::string bytes = ReadFile(path);
  const size_t end = bytes.find("end_header\n");
  if (bytes.rfind("ply\n", 0) != 0 || end == std::string::npos) throw Error(Msg() << path.string() << ": not a PLY file");
  std::istringstream head(bytes.substr(0, end));
  std::string line, format;
  size_t count = 0;
  std::vector<std::string> properties;
  bool in_vertex = false;
  while (std::getline(head, line)) {
    std::istringstream words(line);
    std::string word;
    words >> word;
    if (word == "format") words >> format;
    if (word == "element") {
      std::string name;
      words >> name;
      in_vertex = name == "vertex";
      if (in_vertex) words >> count;
    }
    if (word == "property" && in_vertex) {
      std::string type, name;
      words >> type >> name;
      properties.push_back(type + " " + name);
    }
  }
  const std::vector<std::string> expected = {"float x", "float y", "float z", "uchar red", "uchar green", "uchar blue"};
  if (properties != expected)
    throw Error(Msg() << path.string() << ": vertex properties must be float x y z, uchar red green blue");
  const size_t data = end + std::strlen("end_header\n"), payload = bytes.size() - data;
  if (format != "binary_little_endian" && format != "ascii")
    throw Error(Msg() << path.string() << ": PLY format '" << format << "' is not read (binary_little_endian or ascii)");
  // The header's count is checked against what the file can hold before anything is sized by it: 15
  // bytes a vertex in binary, at least 12 ("0 0 0 0 0 0" and a separator) in text.
  if (count > (format == "ascii" ? (payload + 1) / 12 : payload / 15))
    throw Error(Msg() << path.string() << ": ends before its " << count << " vertices");
  PointCloud cloud;
  cloud.points.resize(count);
  cloud.colours.resize(count);
  if (format == "binary_little_endian") {
    for (size_t i = 0; i < count; ++i) {
      std::memcpy(cloud.points[i].data(), &bytes[data + 15 * i], 12);
      std::memcpy(cloud.colours[i].data(), &bytes[data + 15 * i + 12], 3);
    }
  } else if (format == "ascii") {
    std::istringstream in(bytes.substr(data));
    for (size_t i = 0; i < count; ++i) {
      int r = 0, g = 0, b = 0;
      if (!(in >> cloud.points[i].x() >> cloud.points[i].y() >> cloud.points[i].z() >> r >> g >> b) || std::min({r, g, b}) < 0 ||
          std::max({r, g, b}) > 255)
        throw Error(Msg() << path.string() << ": vertex " << i << " is malformed");
      cloud.colours[i] << static_cast<uint8_t>(r), static_cast<uint8_t>(g), static_cast<uint8_t>(b);
    }
  }
  return cloud;
}

}  // namespace sparsenvs
