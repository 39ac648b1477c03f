#pragma once
// Analytic cost of the network: multiply-adds counted from the layer shapes (FLOPs = 2 x MACs),
// for `sparsenvs model-info` and the benchmarks' "samples evaluated" columns.
#include <string>
#include <vector>

#include "model/network_config.h"

namespace sparsenvs {

struct ComponentCost {
  std::string name;
  double flops = 0;  // per ray (all coarse and fine samples), or per source image for the feature net
  std::string per;   // "ray" or "image"
};

// Forward-pass FLOPs for V source views and a W x H source image; per-ray entries count the coarse
// pass (N_c samples) and the fine pass (N_c + N_f samples). Elementwise work is not counted.
std::vector<ComponentCost> CostPerRay(const NetworkConfig& config, int views, int width, int height);

}  // namespace sparsenvs
