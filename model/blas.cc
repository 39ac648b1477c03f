#include "model/blas.h"

#include <dlfcn.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <chrono>
#include <vector>
#include <filesystem>

#include <torch/torch.h>

namespace sparsenvs {

namespace {

// Calls fn(handle, info) with the library that provides sgemm_ (only that one counts: an OpenBLAS
// loaded beside it but shadowed is not used); false when there is none.
template <typename Fn>
bool WithBoundBlas(Fn fn) {
  void* const sgemm = dlsym(RTLD_DEFAULT, "sgemm_");
  Dl_info info{};
  if (sgemm == nullptr || dladdr(sgemm, &info) == 0 || info.dli_fname == nullptr) return false;
  void* const handle = dlopen(info.dli_fname, RTLD_LAZY | RTLD_NOLOAD);
  if (handle == nullptr) return false;
  fn(handle, info);
  dlclose(handle);
  return true;
}

// The symbol `name` of that library itself, or nullptr.
void* OwnSymbol(void* handle, const Dl_info& library, const char* name) {
  void* const symbol = dlsym(handle, name);
  Dl_info symbol_info{};
  if (symbol == nullptr || dladdr(symbol, &symbol_info) == 0 || symbol_info.dli_fbase != library.dli_fbase) return nullptr;
  return symbol;
}

}  // namespace

BlasBinding BoundBlas() {
  BlasBinding binding;
  WithBoundBlas([&](void* handle, const Dl_info& info) {
    binding.library = info.dli_fname;
    using ConfigFn = char* (*)();
    using ThreadsFn = int (*)();
    if (auto config = reinterpret_cast<ConfigFn>(OwnSymbol(handle, info, "openblas_get_config"))) {
      if (const char* text = config()) binding.openblas_config = text;
    }
    if (auto threads = reinterpret_cast<ThreadsFn>(OwnSymbol(handle, info, "openblas_get_num_threads"))) binding.threads = threads();
  });
  return binding;
}

bool SetBlasThreads(int threads) {
  bool set = false;
  WithBoundBlas([&](void* handle, const Dl_info& info) {
    using SetFn = void (*)(int);
    if (auto fn = reinterpret_cast<SetFn>(OwnSymbol(handle, info, "openblas_set_num_threads"))) {
      fn(threads);
      set = true;
    }
  });
  return set;
}

std::string DescribeBlas(const BlasBinding& blas) {
  if (blas.library.empty()) return "none loaded";
  const std::string file = std::filesystem::path(blas.library).filename().string();
  if (blas.openblas_config.empty()) return file + " (not OpenBLAS: matrix products run ~2x slower than with libopenblas0-pthread)";
  return blas.openblas_config + " (" + file + "), " + std::to_string(blas.threads) + (blas.threads == 1 ? " thread" : " threads");
}

double MatmulGflops(double seconds) {
  // One product per thread at a time, as the renderer runs one tile per thread: the BLAS itself
  // runs on one thread (SetBlasThreads), so a single product would measure one core. The rate is
  // the products of all threads over the wall time of the whole, so threads that did not run at
  // once are not counted as if they had.
  constexpr int64_t n = 1024;
  const int threads = std::max(1, at::get_num_threads());
  std::vector<int64_t> products(threads, 0);
  using Clock = std::chrono::steady_clock;
  const Clock::time_point start = Clock::now();
  at::parallel_for(0, threads, 1, [&](int64_t begin, int64_t end) {
    for (int64_t t = begin; t < end; ++t) {
      torch::NoGradGuard no_grad;
      const torch::Tensor a = torch::rand({n, n}), b = torch::rand({n, n});
      const Clock::time_point mine = Clock::now();
      do {
        torch::mm(a, b);
        ++products[t];
      } while (std::chrono::duration<double>(Clock::now() - mine).count() < seconds);
    }
  });
  const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
  int64_t total = 0;
  for (int64_t p : products) total += p;
  return 2.0 * n * n * n * static_cast<double>(total) / elapsed / 1e9;
}

}  // namespace sparsenvs
