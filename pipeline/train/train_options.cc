// TrainOptions: their checks and the record of them a checkpoint keeps.
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "io/check.h"
#include "pipeline/train/train.h"

namespace sparsenvs {
using nlohmann::json;

bool IsEvaluationScene(const std::string& folder_name) { return folder_name == "fern" || folder_name == "lego"; }

void TrainOptions::Check() const {
  if (data.empty() && extra_scenes.empty()) throw Error("no training data: give --data and/or --scene");
  if (out.empty()) throw Error("missing --out");
  if (steps < 1) throw Error("--steps must be at least 1");
  if (surface_samples < 0 || surface_context < 0) throw Error("--surface-samples and --surface-context must be >= 0");
  if (surface_samples == 0 && surface_context > 0) throw Error("--surface-context needs --surface-samples");
  if (!(surface_margin >= 0)) throw Error("--surface-margin must be >= 0");
  if (surface_joint && surface_samples == 0) throw Error("--surface-joint needs --surface-samples");
  if (batch_rays < 1) throw Error("--batch-rays must be at least 1");
  if (!(lr > 0 && lr_end > 0)) throw Error("--lr and --lr-end must be positive");
  if (lr_decay_steps < 1) throw Error("--lr-decay-steps must be at least 1");
  if (min_views < 1 || max_views < min_views) throw Error("need 1 <= --min-views <= --max-views");
  if (max_image_size < 32) throw Error("--max-image-size must be at least 32");
  if (!(data_fraction >= 0 && data_fraction < 1)) throw Error("--data-fraction must be in [0, 1)");
  if (!(mirror >= 0 && mirror <= 1)) throw Error("--mirror must be in [0, 1]");
  if (!(feature_scale > 0 && feature_scale <= 4)) throw Error("--feature-scale must be in (0, 4]");
  if (init_adam && init_checkpoint.empty()) throw Error("--init-adam needs --init");
  if (frozen_maps_bytes < 0) throw Error("the budget for frozen feature maps must not be negative");
  if (step_threads < 0) throw Error("--step-threads must not be negative (0: LibTorch's thread count)");
  if (min_samples < 0 || max_samples < min_samples || (max_samples > 0 && min_samples < 2))
    throw Error("--min-samples and --max-samples: both 0 (the network's counts), or 2 <= min <= max");
  if (!(spread >= 0 && spread <= 1)) throw Error("--spread must be in [0, 1]");
  if (pool_factor_max < 2) throw Error("--pool-factor-max must be at least 2 (sources come from the 2·V nearest views or more)");
  if (log_every < 1 || checkpoint_every < 1 || validate_every < 1) throw Error("--log-every, --checkpoint-every and --validate-every must be >= 1");
  if (checkpoint_every % log_every != 0) throw Error("--checkpoint-every must be a multiple of --log-every (so a resumed log lines up)");
  if (keep_every < 0) throw Error("--keep-every must be >= 0");
  if (depth_rays < 0 || !(depth_weight >= 0)) throw Error("--depth-rays and --depth-weight must not be negative");
  if (unseen_rays < 0 || unseen_rays % (kUnseenPatch * kUnseenPatch))
    throw Error(Msg() << "--unseen-rays must be a multiple of " << kUnseenPatch * kUnseenPatch << " (patches of " << kUnseenPatch << "x"
                      << kUnseenPatch << ")");
  if (!(anchor_weight >= 0 && smooth_weight >= 0)) throw Error("--anchor-weight and --smooth-weight must not be negative");
  if (unseen_rays > 0 && anchor_weight > 0 && anchor_checkpoint.empty()) throw Error("--anchor-weight needs the anchor's weights");
  distributed.Check();
  if (batch_rays % distributed.world_size != 0)
    throw Error(Msg() << "--batch-rays " << batch_rays << " does not split evenly over " << distributed.world_size << " ranks");
  try {
    network.Check();
  } catch (const std::invalid_argument& e) {
    throw Error(e.what());
  }
}

json TrainOptionsJson(const TrainOptions& o) {
  json j = {{"data", o.data}, {"extra_scenes", o.extra_scenes}, {"validation_scenes", o.validation_scenes}, {"batch_rays", o.batch_rays},
          {"lr", o.lr}, {"lr_end", o.lr_end}, {"lr_decay_steps", o.lr_decay_steps}, {"min_views", o.min_views},
          {"max_views", o.max_views}, {"max_image_size", o.max_image_size}, {"seed", o.seed},
          {"data_fraction", o.data_fraction}, {"mirror", o.mirror}, {"pool_factor_max", o.pool_factor_max},
          {"min_samples", o.min_samples}, {"max_samples", o.max_samples}, {"init", o.init_checkpoint},
          {"feature_scale", o.feature_scale},
          {"freeze_features", o.freeze_features}, {"init_adam", o.init_adam},
          {"composite_background", o.composite_background}};
  if (o.spread > 0) j["spread"] = o.spread;  // absent: no step's sources are spread
  if (!o.learn.empty()) j["learn"] = o.learn;  // absent: every module learns
  if (o.depth_rays > 0) j["depth_rays"] = o.depth_rays, j["depth_weight"] = o.depth_weight;  // absent: off
  if (o.surface_samples > 0)  // absent: the coarse-to-fine pass
    j["surface_samples"] = o.surface_samples, j["surface_context"] = o.surface_context, j["surface_margin"] = o.surface_margin;
  if (o.surface_joint) j["surface_joint"] = true;  // absent: the surface pass alone
  if (o.unseen_rays > 0)
    j["unseen_rays"] = o.unseen_rays, j["anchor_weight"] = o.anchor_weight, j["smooth_weight"] = o.smooth_weight,
    j["anchor"] = o.anchor_checkpoint;
  return j;
}

}  // namespace sparsenvs
