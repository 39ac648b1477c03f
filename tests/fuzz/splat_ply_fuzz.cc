// A 3D Gaussian splatting PLY (`export --format 3dgs-ply` writes them; any 3DGS PLY of degree >= 1 is read).
#include "pipeline/stages/splat_ply.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(splat_ply) {
  using namespace sparsenvs;
  fuzz::Parse([&] { ReadSplatPly(fuzz::WriteInput("point_cloud.ply", data, size)); });
}
