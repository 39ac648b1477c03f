#include "model/blas.h"

#include <dlfcn.h>

#include <filesystem>

namespace sparsenvs {

BlasBinding BoundBlas() {
  BlasBinding binding;
  void* const sgemm = dlsym(RTLD_DEFAULT, "sgemm_");
  Dl_info info{};
  if (sgemm == nullptr || dladdr(sgemm, &info) == 0 || info.dli_fname == nullptr) return binding;
  binding.library = info.dli_fname;
  // Only the library that provides sgemm_ counts: an OpenBLAS loaded beside it but shadowed is not used.
  void* const handle = dlopen(info.dli_fname, RTLD_LAZY | RTLD_NOLOAD);
  if (handle == nullptr) return binding;
  using ConfigFn = char* (*)();
  if (auto config = reinterpret_cast<ConfigFn>(dlsym(handle, "openblas_get_config"))) {
    Dl_info config_info{};
    if (dladdr(reinterpret_cast<void*>(config), &config_info) != 0 && config_info.dli_fbase == info.dli_fbase) {
      if (const char* text = config()) binding.openblas_config = text;
    }
  }
  dlclose(handle);
  return binding;
}

std::string DescribeBlas(const BlasBinding& blas) {
  if (blas.library.empty()) return "none loaded";
  const std::string file = std::filesystem::path(blas.library).filename().string();
  if (blas.openblas_config.empty()) return file + " (not OpenBLAS: matrix products run ~2x slower than with libopenblas0-pthread)";
  return blas.openblas_config + " (" + file + ")";
}

}  // namespace sparsenvs
