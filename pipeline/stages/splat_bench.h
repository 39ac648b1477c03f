#pragma once
// bench-splats: the splat rasteriser's speed on a workspace's splats, side by side in one process.
#include <string>

namespace sparsenvs {

struct SplatBenchOptions {
  std::string workspace;
  std::string out;  // default: <workspace>/bench/splats.csv
  int repeats = 5;
  void Check() const;
};
// At the first source camera scaled to 504x378 and 1008x756 (the aspect kept: the longer side 504 /
// 1008), per instruction set this CPU runs: forward, and forward + backward, the median of `repeats`;
// writes CSV rows (size, isa, splats, threads, forward_ms, frames_per_second, forward_backward_ms,
// raster_mb, matmul_gflops). Returns the CSV's path.
std::string BenchSplats(const SplatBenchOptions& options);

}  // namespace sparsenvs
