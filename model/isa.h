#pragma once
// The instruction sets the hand-vectorised kernels (model/fused_kernels.h, the splat rasteriser
// model/splats.h) are compiled for, apart from the kernels themselves so that code which only names
// them (the splats' types, their file format) needs no LibTorch.
#include <vector>

namespace sparsenvs {

// Instruction sets the kernels are compiled for. The best one this CPU runs is used; tests run each.
enum class FusionIsa { kBaseline, kAvx2, kAvx512 };
bool CpuRunsIsa(FusionIsa isa);
FusionIsa BestFusionIsa();
// Every instruction set this CPU runs, baseline first (tests and benchmarks run each).
std::vector<FusionIsa> IsasThisCpuRuns();

}  // namespace sparsenvs
