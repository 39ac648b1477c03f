#pragma once
// `sparsenvs average`: the mean of the weights of checkpoints of one network.
#include <string>
#include <vector>

#include "pipeline/render/checkpoint.h"

namespace sparsenvs {

// The weighted mean of the "model/" tensors of checkpoints of one network (weight averaging: runs
// branched from the same weights and averaged often render better than any one of them). Every
// checkpoint must have the same config and the same model tensors (names, shapes, dtypes), except
// the fields that only say how the weights render (coarse_samples, fine_samples,
// composite_background): those are the first checkpoint's, and each one that differed is listed
// with its value in meta["config_kept_from_first"]. Floating tensors are summed, each times its
// weight, in double precision, divided by the sum of the weights and stored in their own dtype; any
// other tensor must be equal in all of them. `weights` (empty: all 1) must be >= 0 with a positive
// sum. The result holds weights only (no optimizer state, no step) and records its inputs, with
// their normalized weights, in meta["averaged_from"]. Throws sparsenvs::Error naming the file
// (`origins`) that differs.
Checkpoint AverageCheckpoints(const std::vector<Checkpoint>& checkpoints, const std::vector<std::string>& origins,
                              std::vector<double> weights = {});

struct AverageOptions {
  std::vector<std::string> checkpoints;
  std::vector<double> weights;  // one per checkpoint; empty: equal
  std::string out;
  void Check() const;
};

// `sparsenvs average`: reads the checkpoints, writes their mean to options.out and returns it. Each
// config field that differed and was taken from the first file is in meta["config_kept_from_first"].
Checkpoint AverageFiles(const AverageOptions& options);

}  // namespace sparsenvs
