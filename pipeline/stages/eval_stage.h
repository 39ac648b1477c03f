#pragma once
// The eval stage: metrics of the rendered stills against the held-out photos, per-view CSV and
// report.html.
#include <string>

#include "pipeline/common/stage_record.h"

namespace sparsenvs {

struct EvalStageOptions {
  std::string workspace;
  std::string lpips;  // TorchScript LPIPS module (optional): forward(a, b) on [1,3,H,W] in [-1,1] -> distance
  bool json = false;  // the command line's --json: metrics.json on stdout, every other line on stderr
  void Check() const;
};
// The eval stage's record.
struct EvalRecord {
  std::string lpips;
  template <typename F>
  static void Fields(F&& f) {
    f("lpips", &EvalRecord::lpips, Recorded::kAlways);
  }
};
// Writes ws/metrics/{metrics.json, per_view.csv, report.html, views/*_error.png}.
void EvalStage(const EvalStageOptions& options);

}  // namespace sparsenvs
