#pragma once
// NumPy .npy files: little-endian float32/float64, C order, header versions 1.0 and 2.0.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace sparsenvs {

enum class NpyDtype { kFloat32, kFloat64 };

// Values are held as double whatever the file's dtype: float32 -> double -> float32 is exact.
struct NpyArray {
  NpyDtype dtype = NpyDtype::kFloat64;
  std::vector<int64_t> shape;
  std::vector<double> data;  // C (row-major) order

  int64_t size() const;
  double at(int64_t row, int64_t col) const { return data[row * shape[1] + col]; }
};

// Throws sparsenvs::Error naming the file for: bad magic, unsupported version, malformed header,
// Fortran order, big-endian or non-float dtypes, and a data size that does not match the shape.
NpyArray ReadNpy(const std::filesystem::path& path);
NpyArray ParseNpy(const std::string& bytes, const std::string& name_for_errors);
// The header is version 1.0 padded to a multiple of 16 bytes, as the numpy that wrote the LLFF
// releases did, so a file we read and write again comes out byte for byte.
std::string SerializeNpy(const NpyArray& array);
void WriteNpy(const std::filesystem::path& path, const NpyArray& array);  // atomic

}  // namespace sparsenvs
