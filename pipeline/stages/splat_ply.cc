#include "pipeline/stages/splat_ply.h"

#include <algorithm>
#include <cstring>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"

namespace sparsenvs {
namespace fs = std::filesystem;

namespace {
constexpr int kRest = kSplatShCoefficients - 1;  // f_rest_* per channel
}  // namespace

std::vector<std::string> SplatPlyProperties() {
  std::vector<std::string> names = {"x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"};
  for (int i = 0; i < 3 * kRest; ++i) names.push_back("f_rest_" + std::to_string(i));
  names.push_back("opacity");
  for (int i = 0; i < 3; ++i) names.push_back("scale_" + std::to_string(i));
  for (int i = 0; i < 4; ++i) names.push_back("rot_" + std::to_string(i));
  return names;
}

void WriteSplatPly(const fs::path& path, const Splats& s) {
  s.CheckShapes();
  const std::vector<std::string> names = SplatPlyProperties();
  std::ostringstream out;
  out << "ply\nformat binary_little_endian 1.0\ncomment sparsenvs splats, degree-1 spherical harmonics\nelement vertex " << s.size() << "\n";
  for (const std::string& n : names) out << "property float " << n << "\n";
  out << "end_header\n";
  std::string bytes = out.str();
  std::vector<float> row(names.size());
  for (size_t i = 0; i < s.size(); ++i) {
    size_t k = 0;
    for (int c = 0; c < 3; ++c) row[k++] = s.position[3 * i + c];
    for (int c = 0; c < 3; ++c) row[k++] = 0;
    const float* sh = &s.sh[3 * kSplatShCoefficients * i];
    for (int c = 0; c < 3; ++c) row[k++] = sh[kSplatShCoefficients * c];
    for (int c = 0; c < 3; ++c)
      for (int j = 1; j < kSplatShCoefficients; ++j) row[k++] = sh[kSplatShCoefficients * c + j];
    row[k++] = s.opacity[i];
    for (int c = 0; c < 3; ++c) row[k++] = s.log_scale[3 * i + c];
    for (int c = 0; c < 4; ++c) row[k++] = s.rotation[4 * i + c];
    bytes.append(reinterpret_cast<const char*>(row.data()), row.size() * sizeof(float));  // little-endian hosts only (x86-64)
  }
  WriteFileAtomic(path, bytes);
}

Splats ReadSplatPly(const fs::path& path) {
  const std::string data = ReadFile(path);
  const std::string origin = path.string();
  const size_t end = data.find("end_header\n");
  if (data.rfind("ply\n", 0) != 0 || end == std::string::npos) throw Error(Msg() << origin << ": not a PLY file (no ply header)");
  std::istringstream header(data.substr(0, end));
  std::string line;
  long long count = -1;
  std::vector<std::string> names;
  bool binary = false, in_vertex = false;
  while (std::getline(header, line)) {
    std::istringstream words(line);
    std::string word;
    words >> word;
    if (word == "format") {
      std::string kind;
      words >> kind;
      binary = kind == "binary_little_endian";
    } else if (word == "element") {
      std::string name;
      words >> name;
      in_vertex = name == "vertex";
      if (in_vertex) words >> count;
    } else if (word == "property" && in_vertex) {
      std::string type, name;
      words >> type >> name;
      if (type != "float") throw Error(Msg() << origin << ": vertex property '" << name << "' is " << type << ", not float (not a 3DGS PLY)");
      names.push_back(name);
    }
  }
  if (!binary) throw Error(Msg() << origin << ": not binary little-endian (a 3DGS PLY is)");
  if (count < 0) throw Error(Msg() << origin << ": no vertex element");
  const std::vector<std::string> want = SplatPlyProperties();
  // A higher degree has more f_rest_* per channel: keep the first kRest of each channel's.
  int rest = 0;
  for (const std::string& n : names) rest += n.rfind("f_rest_", 0) == 0;
  if (rest % 3 || rest < 3 * kRest) throw Error(Msg() << origin << ": " << rest << " f_rest_* properties (a 3DGS PLY of degree >= 1 has 9, 24 or 45)");
  std::vector<int> column(want.size(), -1);
  for (size_t w = 0; w < want.size(); ++w) {
    std::string name = want[w];
    if (name.rfind("f_rest_", 0) == 0) {
      const int i = std::stoi(name.substr(7));
      name = "f_rest_" + std::to_string((i / kRest) * (rest / 3) + i % kRest);
    }
    for (size_t k = 0; k < names.size(); ++k)
      if (names[k] == name) column[w] = static_cast<int>(k);
    if (column[w] < 0 && name[0] != 'n') throw Error(Msg() << origin << ": no vertex property '" << name << "' (not a 3DGS PLY)");
  }
  const size_t stride = names.size() * sizeof(float), body = end + std::strlen("end_header\n");
  if (static_cast<unsigned long long>(count) > (data.size() - body) / std::max<size_t>(stride, 1) || data.size() - body != count * stride)
    throw Error(Msg() << origin << ": holds " << data.size() - body << " bytes of vertices, not " << count << " x " << stride);
  Splats s;
  s.Resize(count);
  std::vector<float> row(names.size());
  for (long long i = 0; i < count; ++i) {
    std::memcpy(row.data(), data.data() + body + i * stride, stride);
    auto at = [&](size_t w) { return column[w] < 0 ? 0.0f : row[column[w]]; };
    size_t w = 0;
    for (int c = 0; c < 3; ++c) s.position[3 * i + c] = at(w++);
    w += 3;
    float* sh = &s.sh[3 * kSplatShCoefficients * i];
    for (int c = 0; c < 3; ++c) sh[kSplatShCoefficients * c] = at(w++);
    for (int c = 0; c < 3; ++c)
      for (int j = 1; j < kSplatShCoefficients; ++j) sh[kSplatShCoefficients * c + j] = at(w++);
    s.opacity[i] = at(w++);
    for (int c = 0; c < 3; ++c) s.log_scale[3 * i + c] = at(w++);
    for (int c = 0; c < 4; ++c) s.rotation[4 * i + c] = at(w++);
  }
  if (!s.AllFinite()) throw Error(Msg() << origin << ": holds values that are not finite");
  return s;
}

}  // namespace sparsenvs
