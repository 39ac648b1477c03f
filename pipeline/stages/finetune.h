#pragma once
// The finetune stage (optional, resumable): the infer stage's weights trained on the workspace's
// source views.
#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/common/stage_record.h"

namespace sparsenvs {

constexpr char kColourHead[] = "color_in,color_mlp";  // the modules of the colour head (FinetuneOptions::learn)

struct FinetuneOptions {
  std::string workspace;
  // "network": the infer stage's weights trained on the source views; "splats": a set of 3D
  // Gaussians seeded by the network and fitted to the source views (pipeline/stages/splat_finetune.cc).
  std::string method = "network";
  int steps = 1000;  // total steps; rerun with more to continue
  // --method splats: the pseudo-views (poses of the camera path through the sources that the network
  // renders), the share of steps on them and their weight, the weight of holding the splats' depth
  // to the network's there (0.1: docs/experiments.md, "Splats under the sparse-input protocol"), and
  // the scale at which the network renders the seeds and the pseudo-views (SplatSeedOptions,
  // SplatFitOptions).
  int splat_pseudo_views = 12;
  double splat_pseudo_share = 0.25, splat_pseudo_weight = 1, splat_depth_weight = 0.1, splat_render_scale = 0.5;
  int batch_rays = 512;
  double lr = 1e-4;
  bool freeze_features = false;  // train only the per-ray network (view fusion, ray attention, density and colour heads)
  bool adam_from_base = false;   // Adam starts from the base weights' moments (where their checkpoint has them), not afresh
  // TrainOptions::learn: only these modules learn; "all": every module; empty: every module, or
  // only the colour head (kColourHead) on a scene of three views or fewer.
  std::string learn = "";
  // Each view's HeldOutPatch of this side (a fraction of its width and height) stays out of the loss;
  // at the end the base and the fine-tuned weights render those patches from the other views, and
  // the fine-tuned weights are kept only where they score no lower (0: no patch, no check).
  double hold_out = 0.25;
  std::string keep = "auto";  // auto: as the check says; finetuned / base: these, whatever it says
  // Depth from the sfm points (TrainOptions::depth_rays / depth_weight; imported scenes have none).
  int depth_rays = 64;
  double depth_weight = 0.1;
  // Views between and around the sources (TrainOptions::unseen_rays, anchor_weight, smooth_weight;
  // the anchor is the base weights).
  int unseen_rays = 64;
  double anchor_weight = 1, smooth_weight = 0.1;
  int checkpoint_every = 50;
  int seed = 0;
  int step_threads = 0;  // TrainOptions::step_threads (0: LibTorch's thread count); not a setting of the run
  void Check() const;
};
// Fine-tunes the infer stage's weights on the workspace's source views (each in turn the target,
// the others its sources) into ws/model/finetune/latest.ckpt, or with method "splats" fits 3D
// Gaussians into ws/model/splats/ (FinetuneSplats); a killed run continues on rerun. The record says
// what later stages use ("kept": "finetuned", "splats" or "base", by the held-out check).
void Finetune(const FinetuneOptions& options);
void FinetuneSplats(const FinetuneOptions& options);

// The options that decide what a fine-tune computes, as its record names them. The record adds what
// the run resolved: the modules that learnt, the depth rays the points allowed, the base weights,
// the seconds per 1k steps and the check's outcome ("kept"; absent: the fine-tuned weights).
struct FinetuneUnseen {
  int rays = 0;
  double anchor_weight = 0, smooth_weight = 0;
  template <typename F>
  static void Fields(F&& f) {
    f("rays", &FinetuneUnseen::rays, Recorded::kAlways), f("anchor_weight", &FinetuneUnseen::anchor_weight, Recorded::kAlways),
        f("smooth_weight", &FinetuneUnseen::smooth_weight, Recorded::kAlways);
  }
};
struct FinetuneRecord {
  std::string method = "network";  // absent: the network (records from before splats)
  int steps = 0, batch_rays = 0, seed = 0;
  double lr = 0, hold_out = 0;
  FinetuneUnseen unseen;
  bool freeze_features = false, adam_from_base = false;  // absent: the feature net learns, Adam starts afresh
  static FinetuneRecord Of(const FinetuneOptions& o) {
    return {o.method, o.steps, o.batch_rays, o.seed, o.lr, o.hold_out, {o.unseen_rays, o.anchor_weight, o.smooth_weight}, o.freeze_features,
            o.adam_from_base};
  }
  template <typename F>
  static void Fields(F&& f) {
    f("method", &FinetuneRecord::method, Recorded::kWhenSet), f("steps", &FinetuneRecord::steps, Recorded::kAlways), f("lr", &FinetuneRecord::lr, Recorded::kAlways),
        f("batch_rays", &FinetuneRecord::batch_rays, Recorded::kAlways), f("seed", &FinetuneRecord::seed, Recorded::kAlways),
        f("hold_out", &FinetuneRecord::hold_out, Recorded::kAlways), f("unseen", &FinetuneRecord::unseen, Recorded::kAlways),
        f("freeze_features", &FinetuneRecord::freeze_features, Recorded::kWhenSet),
        f("adam_from_base", &FinetuneRecord::adam_from_base, Recorded::kWhenSet);
  }
};

}  // namespace sparsenvs
