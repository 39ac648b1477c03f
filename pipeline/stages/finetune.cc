#include "pipeline/stages/finetune.h"

#include <algorithm>
#include <cstdio>
#include <utility>

#include "io/check.h"
#include "io/digest.h"
#include "pipeline/common/stage.h"
#include "pipeline/stages/finetune_data.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/train/train.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

void FinetuneOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (steps < 1) throw Error("--steps must be at least 1");
  if (batch_rays < 1 || !(lr > 0)) throw Error("--batch-rays and --lr must be positive");
  if (checkpoint_every < 10 || checkpoint_every % 10) throw Error("--checkpoint-every must be a positive multiple of 10");
  if (step_threads < 0) throw Error("--step-threads must not be negative (0: LibTorch's thread count)");
  if (!(hold_out >= 0 && hold_out <= 0.5)) throw Error("--hold-out must be in [0, 0.5] (a fraction of the width and height; 0: none)");
  if (method != "network" && method != "splats") throw Error(Msg() << "--method must be network or splats, not '" << method << "'");
  if (splat_pseudo_views < 0 || !(splat_pseudo_share >= 0 && splat_pseudo_share < 1) || !(splat_pseudo_weight >= 0) || !(splat_depth_weight >= 0))
    throw Error("--splat-pseudo-views, --splat-pseudo-weight and --splat-depth-weight must be >= 0, --splat-pseudo-share in [0, 1)");
  if (!(splat_render_scale > 0 && splat_render_scale <= 1)) throw Error("--splat-render-scale must be in (0, 1]");
  if (keep != "auto" && keep != "finetuned" && keep != "base") throw Error(Msg() << "--keep must be auto, finetuned or base, not '" << keep << "'");
}

namespace {

}  // namespace

TrainingScene SourceScene(const Workspace& ws, const InferRecord& infer, double hold_out) {
  TrainingScene all = WorkspaceScene(ws, infer.resolution);
  TrainingScene scene;
  scene.name = all.name;
  scene.kind = all.kind;
  for (TrainingView& v : all.views)
    if (v.split == "train") scene.views.push_back(std::move(v));
  if (hold_out > 0) HoldOutPatches(&scene, hold_out);
  if (scene.views.size() < 2)
    throw Error(Msg() << ws.CamerasPath().string() << ": has " << scene.views.size()
                      << " usable source view; finetune needs at least 2 (each view is the target of the others)");
  return scene;
}

namespace {

// The modules that learn (TrainOptions::learn; empty: all). Each view is the target of the others:
// with three views or fewer a step fuses fewer sources than render's three, and adapting view
// fusion or density to that fusion lowered the held-out views (by up to 4 dB on beer), where the
// colour head alone did not (docs/experiments.md, "Fine-tuning on three views"). So on such scenes
// only the colour head learns unless --learn says otherwise; with the points and the anchor, more of
// the network still gained nothing on beer ("Fine-tuning that pays with three photos").
std::string ModulesThatLearn(const FinetuneOptions& o, size_t views) {
  const bool few = views <= 3;
  const std::string learn = o.learn == "all" ? "" : !o.learn.empty() ? o.learn : few ? kColourHead : "";
  if (few)
    std::fprintf(stderr,
                 "finetune: notice: with %zu views each target is drawn from the other %zu, render draws from 3; %s "
                 "(docs/experiments.md, \"Fine-tuning on three views\")\n",
                 views, views - 1,
                 learn == kColourHead ? "only the colour head learns (--learn all: every module, which lowered held-out views here)"
                                      : "fine-tunes of more than the colour head lowered held-out views here");
  return learn;
}

// Whether anything but the colour head learns (depth depends on the density alone: with only the
// colour head learning, points would cost rays and teach nothing). A misspelt module is refused
// here, before an earlier run is replaced.
bool GeometryLearns(const std::string& base, const std::string& learn) {
  if (learn.empty()) return true;
  Network probe(LoadCheckpoint(base).config);
  LearnOnly(probe, learn);
  const auto named = probe->named_parameters();
  return std::any_of(named.begin(), named.end(), [](const auto& p) {
    return p.value().requires_grad() && p.key().rfind("color_in", 0) != 0 && p.key().rfind("color_mlp", 0) != 0;
  });
}

// The training run a fine-tune is: the scene's views as targets of each other from the base weights.
TrainOptions FinetuneTrainOptions(const FinetuneOptions& o, const Workspace& ws, const InferRecord& infer, const std::string& base,
                                  const std::string& learn, double feature_scale, size_t views, bool with_points) {
  TrainOptions t;
  t.out = ws.FinetuneDir().string();
  t.steps = o.steps;
  t.resume = fs::exists(ws.FinetunedWeightsPath());
  t.batch_rays = o.batch_rays;
  t.lr = o.lr;
  t.lr_end = o.lr / 10;
  t.lr_decay_steps = o.steps;
  t.min_views = t.max_views = std::min<int>(4, static_cast<int>(views) - 1);
  t.max_image_size = infer.resolution;
  t.log_every = 10;
  t.checkpoint_every = o.checkpoint_every;
  t.validate_every = 1 << 30;
  t.seed = o.seed;
  t.init_checkpoint = base;
  t.freeze_features = o.freeze_features;
  t.init_adam = o.adam_from_base;
  t.learn = learn;
  t.feature_scale = feature_scale;
  t.step_threads = o.step_threads;
  if (with_points) t.depth_rays = o.depth_rays, t.depth_weight = o.depth_weight;
  if (o.unseen_rays > 0 && (o.anchor_weight > 0 || o.smooth_weight > 0)) {
    t.unseen_rays = o.unseen_rays, t.anchor_weight = o.anchor_weight, t.smooth_weight = o.smooth_weight;
    t.anchor_checkpoint = base;
  }
  return t;
}

// The held-out check: fine-tuned weights that render the held-out patches worse are not handed on.
// Returns which weights later stages get ("finetuned" or "base") and why; the table goes into params.
std::pair<std::string, std::string> HeldOutCheck(const FinetuneOptions& o, const Workspace& ws, const TrainingScene& scene,
                                                 const std::string& base, double feature_scale, json* params) {
  std::string kept = "finetuned", why = "no held-out check (--hold-out 0)";
  if (o.hold_out > 0) {
    const std::string tuned = ws.FinetunedWeightsPath().string();
    Network before = NetworkFromCheckpoint(LoadCheckpoint(base), base), after = NetworkFromCheckpoint(LoadCheckpoint(tuned), tuned);
    before->eval(), after->eval();
    const std::vector<HeldOutScore> scores = ScoreHeldOutPatches(scene, o.hold_out, before, after, feature_scale);
    json table = json::array();
    for (const HeldOutScore& s : scores) {
      table.push_back({{"view", s.view}, {"pixels", s.pixels}, {"base_psnr", s.base_psnr}, {"finetuned_psnr", s.tuned_psnr}});
      std::printf("finetune: held-out patch %-16s %6d px  base %6.2f dB  fine-tuned %6.2f dB\n", s.view.c_str(), s.pixels, s.base_psnr,
                  s.tuned_psnr);
    }
    (*params)["held_out_check"] = table;
    const HeldOutScore& mean = scores.back();
    if (!(mean.tuned_psnr >= mean.base_psnr)) kept = "base";  // NaN weights too
    char line[96];
    std::snprintf(line, sizeof line, "held-out patches: fine-tuned %.2f dB, base %.2f dB", mean.tuned_psnr, mean.base_psnr);
    why = line;
  }
  if (o.keep != "auto") {
    why += kept == o.keep ? "" : "; --keep " + o.keep + " overrides it";
    kept = o.keep;
  }
  return {kept, why};
}

}  // namespace

void Finetune(const FinetuneOptions& o) {
  if (o.method == "splats") return FinetuneSplats(o);
  const StageStart start(o.workspace);
  const Workspace& ws = start.ws;
  const InferRecord infer = RequireInfer(ws, "finetune");
  const std::string base = InferWeights(infer);
  TrainingScene scene = SourceScene(ws, infer, o.hold_out);
  const std::string learn = ModulesThatLearn(o, scene.views.size());
  const bool geometry_learns = GeometryLearns(base, learn);
  const SfmPoints points = !(o.depth_rays > 0 && o.depth_weight > 0) ? SfmPoints{0, 0, "no depth from points (--depth-weight 0)"}
                           : !geometry_learns
                               ? SfmPoints{0, 0, "no depth from points: only the colour head learns, and depth does not depend on it"}
                               : AttachSfmPoints(ws, &scene);
  if (points.fallback.empty())
    std::printf("finetune: depth from %d sfm points (%lld observations in %zu views)\n", points.points,
                static_cast<long long>(points.observations), scene.views.size());
  else
    std::fprintf(stderr, "finetune: notice: %s\n", points.fallback.c_str());
  // A run with other settings or other base weights is not continued but replaced.
  const fs::path dir = ws.FinetuneDir();
  json settings = {{"base_digest", DigestFile(base)}, {"lr", o.lr}, {"batch_rays", o.batch_rays}, {"seed", o.seed},
                   {"views", scene.views.size()}};
  json params = RecordParams(FinetuneRecord::Of(o));
  params["base"] = base;
  for (const char* key : {"freeze_features", "adam_from_base", "hold_out", "unseen"})
    if (params.contains(key)) settings[key] = params[key];
  if (!learn.empty()) settings["learn"] = params["learn"] = learn;
  settings["depth"] = params["depth"] = json{{"rays", points.fallback.empty() ? o.depth_rays : 0}, {"weight", o.depth_weight}};
  // The sources are encoded as infer and render encode them.
  const double feature_scale = infer.feature_scale;
  if (feature_scale != 1) settings["feature_scale"] = params["feature_scale"] = feature_scale;
  StartOverUnlessSettingsMatch(dir, finetune_layout::Settings(dir), settings, "settings or base weights changed; starting over");

  const TrainSummary summary = TrainOnScenes(
      FinetuneTrainOptions(o, ws, infer, base, learn, feature_scale, scene.views.size(), points.fallback.empty()), {scene}, {});
  if (summary.last_step < o.steps)
    throw Error(Msg() << "finetune stopped at step " << summary.last_step << " of " << o.steps << "; rerun it to continue");
  const double seconds_per_1k = 1000 * summary.seconds / std::max(1, summary.last_step);
  params["seconds_per_1k_steps"] = seconds_per_1k;
  if (summary.last_step > summary.first_step)
    std::printf("finetune: %d steps on %zu views (last logged PSNR %.2f dB, %.0f s per 1k steps) -> %s\n", summary.last_step,
                scene.views.size(), summary.last_psnr, seconds_per_1k, ws.Relative(ws.FinetunedWeightsPath()).c_str());
  else
    std::printf("finetune: %s already holds %d steps\n", ws.Relative(ws.FinetunedWeightsPath()).c_str(), summary.last_step);
  const auto [kept, why] = HeldOutCheck(o, ws, scene, base, feature_scale, &params);
  params["kept"] = kept;
  StageRecord record = DoneRecord(ws, params, {{base, settings["base_digest"]}}, {ws.FinetunedWeightsPath()}, start.timer);
  record.message = Msg() << "kept the " << (kept == "base" ? "base weights" : "fine-tuned weights") << "; " << why;
  ws.WriteStage(StageName::kFinetune, record);
  std::printf("finetune: %s\n", record.message.c_str());
}

}  // namespace sparsenvs
