#include "io/npy.h"

#include <cmath>
#include <cstring>
#include <cctype>
#include <cstdint>
#include <limits>
#include <vector>

#include "io/atomic_file.h"
#include "io/check.h"

namespace sparsenvs {
namespace {

constexpr char kMagic[] = "\x93NUMPY";
constexpr size_t kMagicSize = 6;

std::string DtypeDescr(NpyDtype dtype) { return dtype == NpyDtype::kFloat32 ? "<f4" : "<f8"; }
size_t ItemSize(NpyDtype dtype) { return dtype == NpyDtype::kFloat32 ? 4 : 8; }

// Finds `'key': value` in the header dict and returns value's text: a (...) tuple, a quoted string
// or a word. Scanned by hand: a regular expression recurses once per character here, and the header
// is as long as the file says (a long one overflowed the stack).
std::string HeaderField(const std::string& header, const std::string& key, const std::string& name) {
  auto space = [&](size_t p) {
    while (p < header.size() && std::isspace(static_cast<unsigned char>(header[p]))) ++p;
    return p;
  };
  for (const char quote : {'\'', '"'}) {
    const std::string quoted = quote + key + quote;
    for (size_t at = header.find(quoted); at != std::string::npos; at = header.find(quoted, at + 1)) {
      size_t p = space(at + quoted.size());
      if (p >= header.size() || header[p] != ':') continue;
      p = space(p + 1);
      if (p >= header.size()) break;
      const char first = header[p];
      size_t end = std::string::npos;
      if (first == '(') end = header.find(')', p);
      else if (first == '\'' || first == '"') end = header.find(first, p + 1);
      else if (std::isalpha(static_cast<unsigned char>(first)))
        for (end = p; end + 1 < header.size() && std::isalpha(static_cast<unsigned char>(header[end + 1]));) ++end;
      if (end != std::string::npos) return header.substr(p, end - p + 1);
    }
  }
  throw Error(Msg() << name << ": .npy header has no '" << key << "' field: " << header);
}

// The dimensions of a shape tuple "(3, 4)", "(17,)", "()"; each at most 12 digits.
std::vector<int64_t> ParseShape(const std::string& text, const std::string& name) {
  auto bad = [&] { return Error(Msg() << name << ": bad shape in .npy header: " << text); };
  std::vector<int64_t> shape;
  size_t p = 1;
  auto space = [&] {
    while (p < text.size() && text[p] == ' ') ++p;
  };
  for (;;) {
    space();
    if (p < text.size() && text[p] == ')') return shape;
    const size_t digits = p;
    while (p < text.size() && std::isdigit(static_cast<unsigned char>(text[p]))) ++p;
    if (p == digits) throw bad();
    if (p - digits > 12) throw Error(Msg() << name << ": absurd dimension in .npy shape " << text);
    shape.push_back(std::stoll(text.substr(digits, p - digits)));
    space();
    if (p < text.size() && text[p] == ')') return shape;
    if (p >= text.size() || text[p] != ',') throw bad();
    ++p;
  }
}

}  // namespace

int64_t NpyArray::size() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

NpyArray ParseNpy(const std::string& bytes, const std::string& name) {
  if (bytes.size() < kMagicSize + 4 || std::memcmp(bytes.data(), kMagic, kMagicSize) != 0)
    throw Error(Msg() << name << ": not a .npy file (bad magic bytes)");
  const int major = static_cast<unsigned char>(bytes[6]);
  size_t header_len = 0, header_start = 0;
  if (major == 1) {
    header_len = static_cast<unsigned char>(bytes[8]) | (static_cast<unsigned char>(bytes[9]) << 8);
    header_start = 10;
  } else if (major == 2) {
    if (bytes.size() < 12) throw Error(Msg() << name << ": truncated .npy header");
    for (int i = 0; i < 4; ++i) header_len |= static_cast<size_t>(static_cast<unsigned char>(bytes[8 + i])) << (8 * i);
    header_start = 12;
  } else {
    throw Error(Msg() << name << ": unsupported .npy version " << major << " (only 1.0 and 2.0 are read)");
  }
  if (bytes.size() < header_start + header_len) throw Error(Msg() << name << ": truncated .npy header");
  std::string header = bytes.substr(header_start, header_len);
  while (!header.empty() && (header.back() == '\n' || header.back() == ' ')) header.pop_back();
  if (header.find('{') == std::string::npos || header.find('}') == std::string::npos)
    throw Error(Msg() << name << ": malformed .npy header: " << header);

  NpyArray array;
  std::string descr = HeaderField(header, "descr", name);
  descr = descr.substr(1, descr.size() - 2);
  if (descr == "<f8") {
    array.dtype = NpyDtype::kFloat64;
  } else if (descr == "<f4") {
    array.dtype = NpyDtype::kFloat32;
  } else {
    throw Error(Msg() << name << ": unsupported .npy dtype '" << descr << "' (expected little-endian float32 '<f4' or float64 '<f8')");
  }
  const std::string fortran = HeaderField(header, "fortran_order", name);
  if (fortran == "True") throw Error(Msg() << name << ": Fortran-order .npy arrays are not supported; save it in C order");
  if (fortran != "False") throw Error(Msg() << name << ": bad fortran_order value '" << fortran << "' in .npy header");

  const std::string shape_text = HeaderField(header, "shape", name);
  if (shape_text.front() != '(') throw Error(Msg() << name << ": bad shape in .npy header: " << shape_text);
  array.shape = ParseShape(shape_text, name);
  // The element count, refused before it can overflow (each dimension has at most 12 digits).
  const size_t item = ItemSize(array.dtype);
  uint64_t count = 1;
  for (const int64_t d : array.shape) {
    if (d != 0 && count > (std::numeric_limits<uint64_t>::max() / item) / static_cast<uint64_t>(d))
      throw Error(Msg() << name << ": absurd .npy shape " << shape_text);
    count *= static_cast<uint64_t>(d);
  }
  const size_t expected = count * item;
  const size_t available = bytes.size() - header_start - header_len;
  if (available != expected)
    throw Error(Msg() << name << ": .npy data is " << available << " bytes but shape " << shape_text << " needs " << expected
                      << (available < expected ? " (truncated file)" : ""));
  array.data.resize(array.size());
  const char* data = bytes.data() + header_start + header_len;
  for (int64_t i = 0; i < array.size(); ++i) {
    if (array.dtype == NpyDtype::kFloat64) {
      double v;
      std::memcpy(&v, data + i * 8, 8);
      array.data[i] = v;
    } else {
      float v;
      std::memcpy(&v, data + i * 4, 4);
      array.data[i] = v;
    }
  }
  return array;
}

NpyArray ReadNpy(const std::filesystem::path& path) { return ParseNpy(ReadFile(path), path.string()); }

std::string SerializeNpy(const NpyArray& array) {
  SNV_CHECK_EQ(static_cast<int64_t>(array.data.size()), array.size());
  std::string shape = "(";
  for (size_t i = 0; i < array.shape.size(); ++i) shape += std::to_string(array.shape[i]) + (array.shape.size() == 1 || i + 1 < array.shape.size() ? ", " : "");
  if (array.shape.size() == 1) shape.pop_back();  // "(5,)"
  shape += ")";
  std::string header = "{'descr': '" + DtypeDescr(array.dtype) + "', 'fortran_order': False, 'shape': " + shape + ", }";
  const size_t unpadded = kMagicSize + 2 + 2 + header.size() + 1;
  header.append((16 - unpadded % 16) % 16, ' ');
  header += '\n';
  SNV_CHECK_LE(header.size(), 65535u);

  std::string out(kMagic, kMagicSize);
  out += '\x01';
  out += '\x00';
  out += static_cast<char>(header.size() & 0xff);
  out += static_cast<char>(header.size() >> 8);
  out += header;
  const size_t item = ItemSize(array.dtype);
  const size_t offset = out.size();
  out.resize(offset + array.data.size() * item);
  for (size_t i = 0; i < array.data.size(); ++i) {
    if (array.dtype == NpyDtype::kFloat64) {
      std::memcpy(&out[offset + i * 8], &array.data[i], 8);
    } else {
      const float v = static_cast<float>(array.data[i]);
      std::memcpy(&out[offset + i * 4], &v, 4);
    }
  }
  return out;
}

void WriteNpy(const std::filesystem::path& path, const NpyArray& array) { WriteFileAtomic(path, SerializeNpy(array)); }

}  // namespace sparsenvs
