#pragma once
// `sparsenvs run`: every stage from photos to the report, each skipped when it is up to date.
#include <string>

#include "pipeline/stages/eval_stage.h"
#include "pipeline/stages/finetune.h"
#include "pipeline/stages/infer.h"
#include "pipeline/stages/render_stage.h"
#include "pipeline/sfm/sfm.h"

namespace sparsenvs {

struct RunOptions {
  std::string images, workspace, holdout;  // holdout: folder of photos registered as evaluation targets
  std::string from, only;                  // rerun from this stage on / only this stage
  bool force = false;                      // rerun every stage (sfm: and replace another run's photos)
  bool json = false;  // the command line's --json: metrics.json on stdout, every other line on stderr
  int finetune_steps = 0;  // --finetune: fine-tuning steps (0: no finetune stage)
  // Each stage's options, bound to the flags its own command binds. Their workspace (and sfm's
  // images, force, and finetune's steps) are run's own: WithStageInputs fills them in.
  SfmOptions sfm;
  InferOptions infer;
  FinetuneOptions finetune;
  RenderStageOptions render;
  EvalStageOptions eval;
  void Check() const;
  // These options with run's workspace, photos, force and fine-tuning steps in each stage's options.
  RunOptions WithStageInputs() const;
};
void RunPipeline(const RunOptions& options);

// The stages `run` chains, in order.
inline constexpr const char* kRunStages[] = {StageName::kSfm,      StageName::kRegister, StageName::kNormalize, StageName::kInfer,
                                             StageName::kFinetune, StageName::kRender,   StageName::kEval};

}  // namespace sparsenvs
