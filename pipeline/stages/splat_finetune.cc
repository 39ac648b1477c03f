// finetune --method splats: 3D Gaussians seeded by the network, fitted to the source photos (their
// held-out patches masked) and to the network's renders of views between and around them, kept only
// if they render the held-out patches no worse than the network does.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "io/check.h"
#include "io/digest.h"
#include "pipeline/common/stage.h"
#include "pipeline/common/metrics.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/weights.h"
#include "pipeline/stages/finetune.h"
#include "pipeline/stages/finetune_data.h"
#include "pipeline/stages/splat_viewer.h"
#include "pipeline/stages/splat_views.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/train/train_log.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// The leave-one-out check's fit: at most this many steps (the fit it checks may have more).
constexpr int kSplatCheckSteps = 500;
// The splats are kept only when their leave-one-out render beats the network's by this much. Chosen
// on the validation scenes (docs/experiments.md, "Splats under the sparse-input protocol"): the two
// scenes the splats lowered (by 0.2 and 1.6 dB) passed the check by 0.16 and 0.19 dB without it.
constexpr double kSplatCheckMargin = 0.5;

// How the network renders the seeds: its own sample counts, as render uses them.
ViewConfig SeedConfig(const Network& network, const TrainingScene& scene, double feature_scale) {
  ViewConfig config;
  config.render.coarse_samples = network->config.coarse_samples;
  config.render.fine_samples = network->config.fine_samples;
  config.render.inverse_depth = scene.kind == SceneKind::kForwardFacing;
  SetRenderBackgrounds(network->config, scene.background, &config.render);
  config.feature_scale = feature_scale;
  return config;
}

std::array<float, 3> Background(const TrainingScene& scene) { return scene.background.value_or(std::array<float, 3>{0, 0, 0}); }

struct SplatCheck {
  std::string kept, why;
  json record = json::object();
};

// The source a leave-one-out check holds out: the one nearest the sources' mean centre (the middle
// one of three in a row), so that it lies between the others as a user's new views do.
int MiddleSource(const TrainingScene& scene) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const TrainingView& v : scene.views) mean += v.cam_from_world.centre / static_cast<double>(scene.views.size());
  int best = 0;
  for (size_t i = 1; i < scene.views.size(); ++i)
    if ((scene.views[i].cam_from_world.centre - mean).norm() < (scene.views[best].cam_from_world.centre - mean).norm()) best = static_cast<int>(i);
  return best;
}

double ImagePsnr(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat clamped;
  cv::min(cv::max(a, 0.0), 1.0, clamped);
  return Psnr(clamped, b);
}

// Whether the splats pay, measured where a user's views are: with three sources or more, the same
// recipe fitted to all sources but the middle one (check_steps steps, from its own seed), its render
// of that photo against the network's render of it from the same others. With two sources there is
// no view between them: each source's held-out patch from the splats against the network's render
// of it from the other source (a weaker test: a patch lies at a source's pose).
SplatCheck CheckSplats(const FinetuneOptions& o, const TrainingScene& scene, Network& network, const ViewConfig& config,
                       const SplatSeedOptions& seed_options, const SplatFitOptions& fit, const Splats& splats, double near) {
  SplatCheck c;
  const int n = static_cast<int>(scene.views.size());
  if (o.hold_out <= 0) {
    c.kept = "splats", c.why = "no check (--hold-out 0)";
  } else if (n >= 3) {
    const int left = MiddleSource(scene);
    TrainingScene others = scene;
    others.views.erase(others.views.begin() + left);
    for (TrainingView& v : others.views) v.supervision = {};
    SplatFitOptions short_fit = fit;
    short_fit.steps = std::min(o.steps, kSplatCheckSteps);
    std::printf("finetune: check: splats fitted without %s (%d steps) against the network, both rendering it from the other %d sources\n",
                scene.views[left].name.c_str(), short_fit.steps, n - 1);
    SplatSeed seed = SeedSplats(network, others, config, seed_options);
    SplatFitState state;
    state.splats = std::move(seed.splats), state.extent = seed.extent;
    FitSplats(seed.views, short_fit, &state);
    const TrainingView& view = scene.views[left];
    const cv::Mat truth = TensorToImage(ToFloatImage(ViewImage(view)));
    const double splats_psnr = ImagePsnr(RenderSplatView(state.splats, view.camera, view.cam_from_world, near, fit.background).rgb, truth);
    std::vector<int> rest;
    for (int i = 0; i < n; ++i)
      if (i != left) rest.push_back(i);
    FeatureCache cache;
    const double network_psnr = ImagePsnr(RenderView(network, scene, left, rest, config, &cache).rgb, truth);
    c.kept = splats_psnr >= network_psnr + kSplatCheckMargin ? "splats" : "base";
    char line[160];
    std::snprintf(line, sizeof line, "%s left out: splats %.2f dB, network %.2f dB (the splats must lead by %.1f dB)", view.name.c_str(), splats_psnr,
                  network_psnr, kSplatCheckMargin);
    c.why = line;
    c.record = {{"kind", "leave-one-out"}, {"view", view.name}, {"steps", short_fit.steps}, {"splats_psnr", splats_psnr},
                {"network_psnr", network_psnr}, {"margin", kSplatCheckMargin}};
  } else {
    const std::vector<HeldOutScore> base = ScoreHeldOutPatches(scene, o.hold_out, network, network, config.feature_scale);
    double sum = 0;
    int64_t count = 0;
    json table = json::array();
    for (int k = 0; k < n; ++k) {
      const TrainingView& view = scene.views[k];
      const SplatView r = RenderSplatView(splats, view.camera, view.cam_from_world, near, fit.background);
      const torch::Tensor image = ToFloatImage(ViewImage(view)).contiguous();
      const auto pixel = image.accessor<float, 3>();
      const int w = view.camera.width;
      const std::vector<int64_t> picks = HeldOutPixels(k, n, w, view.camera.height, o.hold_out);
      double se = 0;
      const int64_t m = static_cast<int64_t>(picks.size());
      for (int64_t i : picks)
        for (int ch = 0; ch < 3; ++ch) {
          const double d = std::clamp(r.rgb.at<cv::Vec3f>(i / w, i % w)[ch], 0.0f, 1.0f) - pixel[ch][i / w][i % w];
          se += d * d / 3;
        }
      sum += se, count += m;
      table.push_back({{"view", view.name}, {"pixels", m}, {"network_psnr", base[k].base_psnr}, {"splats_psnr", -10 * std::log10(se / std::max<int64_t>(m, 1))}});
    }
    const double network_psnr = base.back().base_psnr, splats_psnr = -10 * std::log10(sum / std::max<int64_t>(count, 1));
    c.kept = splats_psnr >= network_psnr ? "splats" : "base";
    char line[128];
    std::snprintf(line, sizeof line, "held-out patches (two sources: no view between them to leave out): splats %.2f dB, network %.2f dB", splats_psnr,
                  network_psnr);
    c.why = line;
    c.record = {{"kind", "held-out patches"}, {"views", table}, {"splats_psnr", splats_psnr}, {"network_psnr", network_psnr}};
  }
  if (o.keep != "auto") {
    const std::string forced = o.keep == "finetuned" ? "splats" : "base";
    if (forced != c.kept) c.why += "; --keep " + o.keep + " overrides it";
    c.kept = forced;
  }
  return c;
}

}  // namespace

void FinetuneSplats(const FinetuneOptions& o) {
  const StageStart start(o.workspace);
  const Workspace& ws = start.ws;
  const InferRecord infer = RequireInfer(ws, "finetune");
  const std::string base = InferWeights(infer);
  const TrainingScene scene = SourceScene(ws, infer, o.hold_out);
  Network network = NetworkFromCheckpoint(LoadCheckpoint(base), base);
  network->eval();
  SplatSeedOptions seed_options;
  seed_options.pseudo_views = o.splat_pseudo_views;
  seed_options.render_scale = o.splat_render_scale;
  SplatFitOptions fit;
  fit.steps = o.steps, fit.seed = o.seed, fit.background = Background(scene);
  fit.pseudo_share = o.splat_pseudo_share, fit.pseudo_weight = o.splat_pseudo_weight, fit.depth_weight = o.splat_depth_weight;
  const json recipe = {{"pseudo_views", o.splat_pseudo_views}, {"pseudo_share", o.splat_pseudo_share}, {"pseudo_weight", o.splat_pseudo_weight},
                       {"depth_weight", o.splat_depth_weight}, {"render_scale", o.splat_render_scale}};
  // A fit with other settings, views or base weights is not continued but replaced.
  const fs::path dir = ws.SplatsDir();
  json views = json::array();
  for (const TrainingView& v : scene.views) views.push_back(v.name);
  const json settings = {{"base_digest", DigestFile(base)}, {"seed", o.seed}, {"hold_out", o.hold_out}, {"views", views},
                         {"feature_scale", infer.feature_scale}, {"resolution", infer.resolution}, {"recipe", recipe}};
  StartOverUnlessSettingsMatch(dir, splats_layout::Settings(dir), settings, "settings, views or base weights changed; starting the splats over");

  // The seed and its views, computed once (the network's renders are most of a 1k-step fit's time).
  std::vector<FitView> fit_views;
  SplatFitState state;
  const fs::path seed_path = splats_layout::Seed(dir), latest = splats_layout::Latest(dir);
  double seed_seconds = 0;
  if (fs::exists(seed_path) && fs::exists(latest)) {
    const Checkpoint seed = LoadCheckpoint(seed_path);
    fit_views = GetFitViews(seed, seed_path.string());
    seed_seconds = MetaValue(seed, "seconds", 0.0);
    state = GetSplatState(LoadCheckpoint(latest), latest.string());
    std::printf("finetune: continuing %s from step %d (%zu splats)\n", ws.Relative(latest).c_str(), state.step, state.splats.size());
  } else {
    std::printf("finetune: seeding splats from the network's depth at %zu sources and %d views between and around them\n", scene.views.size(),
                seed_options.pseudo_views);
    SplatSeed seed = SeedSplats(network, scene, SeedConfig(network, scene, infer.feature_scale), seed_options);
    seed_seconds = seed.seconds;
    std::printf("finetune: %zu splats seeded in %.1f s\n", seed.splats.size(), seed.seconds);
    Checkpoint views_checkpoint;
    views_checkpoint.config = network->config;
    PutFitViews(seed.views, &views_checkpoint);
    views_checkpoint.meta["seconds"] = seed.seconds;
    SaveCheckpoint(views_checkpoint, seed_path);
    fit_views = std::move(seed.views);
    state.splats = std::move(seed.splats);
    state.extent = seed.extent;
  }
  std::vector<LogRow> rows = ReadLog(splats_layout::Log(dir));
  rows.erase(std::remove_if(rows.begin(), rows.end(), [&](const LogRow& r) { return r.step > state.step; }), rows.end());
  const int first_step = state.step;
  double seconds = 0, loss_sum = 0, psnr_sum = 0;
  int logged = 0;
  auto save = [&](const SplatFitState& s) {
    Checkpoint c;
    c.config = network->config;
    PutSplatState(s, &c);
    c.meta["base"] = base;
    SaveCheckpoint(c, latest);
    WriteLog(splats_layout::Log(dir), rows);
  };
  FitSplats(fit_views, fit, &state, [&](const SplatFitState& s, const SplatFitLog& log) {
    seconds += log.seconds, loss_sum += log.loss, psnr_sum += log.psnr, ++logged;
    if (log.step % 10 == 0 || log.step == fit.steps) {
      rows.push_back({log.step, loss_sum / logged, psnr_sum / logged, 0, seconds});
      loss_sum = psnr_sum = 0, logged = 0;
      if (log.step % 100 == 0 || log.step == fit.steps)
        std::printf("finetune: step %5d  loss %.4f  PSNR %5.2f dB  %zu splats  %.2f s/step\n", log.step, rows.back().loss, rows.back().psnr,
                    log.splats, seconds / std::max(1, log.step - first_step));
    }
    if (log.step % o.checkpoint_every == 0 || log.step == fit.steps) save(s);
  });
  if (state.step == first_step) save(state);
  PlotLog(splats_layout::Curve(dir), rows, {});
  const double seconds_per_1k = state.step > first_step ? 1000 * seconds / (state.step - first_step) : 0;
  std::printf("finetune: %d steps, %zu splats -> %s\n", state.step, state.splats.size(), ws.Relative(latest).c_str());

  double near = 1e300;
  for (const TrainingView& v : scene.views) near = std::min(near, RayRange(v).first);
  {
    // The viewer opens at the first source and orbits the splats' median depth in front of it.
    const TrainingView& first = scene.views.front();
    std::vector<double> depths;
    for (size_t i = 0; i < state.splats.size(); i += 7) {
      const Eigen::Vector3d p(state.splats.position[3 * i], state.splats.position[3 * i + 1], state.splats.position[3 * i + 2]);
      const double z = (first.cam_from_world * p).z();
      if (z > 0) depths.push_back(z);
    }
    std::nth_element(depths.begin(), depths.begin() + depths.size() / 2, depths.end());
    const double depth = depths.empty() ? 1 : depths[depths.size() / 2];
    WriteSplatViewer(splats_layout::Viewer(dir), state.splats, first.camera, first.cam_from_world,
                     first.cam_from_world.centre + depth * first.cam_from_world.ViewDirection(), scene.name + " splats");
  }
  const SplatCheck check = CheckSplats(o, scene, network, SeedConfig(network, scene, infer.feature_scale), seed_options, fit, state.splats, 0.5 * near);
  json params = RecordParams(FinetuneRecord::Of(o));
  params["base"] = base;
  params["kept"] = check.kept;
  params["recipe"] = recipe;
  params["splats"] = state.splats.size();
  params["seed_seconds"] = seed_seconds;
  if (seconds_per_1k > 0) params["seconds_per_1k_steps"] = seconds_per_1k;
  if (!check.record.empty()) params["check"] = check.record;
  StageRecord record = DoneRecord(ws, params, {{base, settings["base_digest"]}}, {latest, splats_layout::Viewer(dir)}, start.timer);
  record.message = Msg() << "kept the " << (check.kept == "base" ? "network (no splats)" : "splats") << "; " << check.why;
  ws.WriteStage(StageName::kFinetune, record);
  std::printf("finetune: %s\n", record.message.c_str());
}

}  // namespace sparsenvs
