// A depth map as data (`render --depth-format`): the first byte picks the format the rest is read
// as, .npy, .pfm or a 16-bit PNG.
#include "io/depth_io.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(depth) {
  using namespace sparsenvs;
  if (size < 1) return;
  const char* const names[3] = {"depth.npy", "depth.pfm", "depth16.png"};
  const auto path = fuzz::WriteInput(names[data[0] % 3], data + 1, size - 1);
  fuzz::Parse([&] { ReadDepthFile(path, 0.001); });
}
