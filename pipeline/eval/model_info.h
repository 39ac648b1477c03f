#pragma once
// `sparsenvs model-info`: what a network is: its configuration, parameters per module and forward
// FLOPs per ray per component.
#include <string>

#include "pipeline/eval/protocol.h"

namespace sparsenvs {

struct ModelInfoOptions {
  std::string checkpoint = kDefaultCheckpoint;  // the weights to describe (found as every command finds the default)
  bool built_in = false;                        // the built-in configuration with random weights instead
  int views = 3, width = 504, height = 378;     // the sources the FLOPs are counted for
  void Check() const;
};

// The description as text: a "checkpoint" line (unless built_in), the config as JSON, parameters
// per module with their total, and the FLOPs per component ending in "total per ray".
std::string ModelInfo(const ModelInfoOptions& options);

}  // namespace sparsenvs
