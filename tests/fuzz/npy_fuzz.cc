// A .npy array, and LLFF's poses_bounds.npy made of it.
#include "io/llff.h"
#include "io/npy.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(npy) {
  using namespace sparsenvs;
  fuzz::Parse([&] {
    const NpyArray array = ParseNpy(std::string(reinterpret_cast<const char*>(data), size), "input.npy");
    PosesBoundsFromNpy(array, "input.npy");
  });
}
