#include "pipeline/eval/model_info.h"

#include <cstdio>
#include <sstream>

#include "io/check.h"
#include "model/cost.h"
#include "model/network.h"
#include "pipeline/render/checkpoint.h"

namespace sparsenvs {
namespace {

std::string Line(const char* format, const std::string& name, double a, double b = 0) {
  char line[160];
  std::snprintf(line, sizeof(line), format, name.c_str(), a, b);
  return line;
}

}  // namespace

void ModelInfoOptions::Check() const {
  if (views < 1 || width < 16 || height < 16) throw Error("--views must be >= 1 and --width/--height >= 16");
  if (!built_in && checkpoint.empty()) throw Error("give --checkpoint, or --built-in for the built-in configuration");
}

std::string ModelInfo(const ModelInfoOptions& o) {
  std::ostringstream out;
  Network network(NetworkConfig{});
  if (!o.built_in) {
    const std::string weights = LocateWeights(o.checkpoint);
    const Checkpoint checkpoint = LoadCheckpoint(weights);
    network = NetworkFromCheckpoint(checkpoint, weights);
    out << "checkpoint " << weights << " (" << WeightsProvenance(checkpoint) << ")\n";
  } else {
    out << "built-in configuration, random weights\n";
  }
  out << "config " << ConfigToJson(network->config).dump() << "\n\nparameters per module:\n";
  double total = 0;
  for (const auto& child : network->named_children()) {
    double n = 0;
    for (const auto& p : child.value()->parameters()) n += p.numel();
    total += n;
    out << Line("  %-16s %10.0f\n", child.key(), n);
  }
  out << Line("  %-16s %10.0f\n", "class_token", network->class_token.numel());
  total += network->class_token.numel();
  out << Line("  %-16s %10.0f (%.2f MB as float32)\n\n", "total", total, total * 4 / 1e6);
  out << "forward FLOPs (" << o.views << " views, " << o.width << "x" << o.height << " sources, " << network->config.coarse_samples
      << " coarse + " << network->config.fine_samples << " fine samples):\n";
  double per_ray = 0;
  for (const ComponentCost& c : CostPerRay(network->config, o.views, o.width, o.height)) {
    out << Line("  %-18s %12.4g per ", c.name, c.flops) << c.per << "\n";
    if (c.per == "ray") per_ray += c.flops;
  }
  out << Line("  %-18s %12.4g per ray\n", "total per ray", per_ray);
  return out.str();
}

}  // namespace sparsenvs
