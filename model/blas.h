#pragma once
// Which BLAS the process's matrix products run on: the library that the dynamic linker bound
// `sgemm_` to (LibTorch's float matmuls call it). OpenBLAS is ~2x faster here than the ATLAS that
// Debian's Ceres links in (see model/CMakeLists.txt); `sparsenvs version` prints this.
#include <string>

namespace sparsenvs {

struct BlasBinding {
  std::string library;  // file of the library whose sgemm_ this process calls; empty if none is loaded
  std::string openblas_config;  // openblas_get_config() of that library; empty unless it is OpenBLAS
  int threads = 0;              // openblas_get_num_threads() of that library; 0 unless it is OpenBLAS
};

BlasBinding BoundBlas();

// Sets the bound OpenBLAS's own thread count; false when the bound BLAS is not OpenBLAS. The
// binary sets 1: LibTorch already spreads its ops over the cores, and OpenBLAS's worker threads
// wait for work by calling sched_yield in a loop, so on 2 cores they took a core from LibTorch's
// threads between products (a fine-tune spent a quarter of its CPU time in the kernel for it).
bool SetBlasThreads(int threads);

// One line for logs: "OpenBLAS 0.3.21 ... (libopenblas.so.0), 1 thread" or the library's file name.
std::string DescribeBlas(const BlasBinding& blas);

// The machine's float matrix-product rate, the calibration figure beside every timing: LibTorch's
// 1024 x 1024 x 1024 product repeated on each of the process's threads at once for about
// `seconds`. -> GFLOP/s of all threads together (2 n^3 flops a product).
double MatmulGflops(double seconds = 0.5);

}  // namespace sparsenvs
