// A point cloud PLY (`render --point-cloud` writes them; binary little-endian or ASCII read).
#include "io/depth_io.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(ply) {
  using namespace sparsenvs;
  fuzz::Parse([&] { ReadPly(fuzz::WriteInput("points.ply", data, size)); });
}
