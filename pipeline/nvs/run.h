#pragma once
// `sparsenvs run`: every stage from photos to the report, each skipped when it is up to date.
#include <string>

#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"

namespace sparsenvs {

struct RunOptions {
  std::string images, workspace, holdout;  // holdout: folder of photos registered as evaluation targets
  std::string checkpoint = kDefaultCheckpoint;
  int finetune = 0;                        // fine-tuning steps (0: none)
  double focal_px = 0;                     // sfm's focal prior (0: from EXIF)
  std::string from, only;                  // rerun from this stage on / only this stage
  bool force = false;                      // rerun every stage
  int resolution = 504;
  bool resolution_given = false;  // InferOptions::resolution_given
  double feature_scale = kDefaultFeatureScale;
  std::string feature_source = "working";
  double render_scale = 1;
  double path_render_scale = 0.5;
  int path_frames = 30;
  int path_size = 256;
  std::string path = "auto";  // RenderStageOptions::path
  double orbit_radius = 0;
  std::string video = "auto";
  bool mirror_average = false;
  bool json = false;  // the command line's --json: metrics.json on stdout, every other line on stderr
  void Check() const;
};
void RunPipeline(const RunOptions& options);

}  // namespace sparsenvs
