#pragma once
// Which BLAS the process's matrix products run on: the library that the dynamic linker bound
// `sgemm_` to (LibTorch's float matmuls call it). OpenBLAS is ~2x faster here than the ATLAS that
// Debian's Ceres links in (see model/CMakeLists.txt); `sparsenvs version` prints this.
#include <string>

namespace sparsenvs {

struct BlasBinding {
  std::string library;  // file of the library whose sgemm_ this process calls; empty if none is loaded
  std::string openblas_config;  // openblas_get_config() of that library; empty unless it is OpenBLAS
};

BlasBinding BoundBlas();

// One line for logs: "OpenBLAS 0.3.21 ... (libopenblas.so.0)" or the library's file name.
std::string DescribeBlas(const BlasBinding& blas);

}  // namespace sparsenvs
