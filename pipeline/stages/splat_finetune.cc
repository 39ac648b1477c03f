// finetune --method splats: 3D Gaussians seeded by the network, fitted to the source photos (their
// held-out patches masked) and to the network's renders of views between and around them, kept only
// if they render the held-out patches no worse than the network does.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/digest.h"
#include "pipeline/common/stage.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/weights.h"
#include "pipeline/stages/finetune.h"
#include "pipeline/stages/finetune_data.h"
#include "pipeline/stages/splat_views.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/train/train_log.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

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
  json table = json::array();
};

// Each source's held-out patch (the pixels ScoreHeldOutPatches scores) from the splats, against the
// network rendering it from the other sources.
SplatCheck CheckSplats(const FinetuneOptions& o, const TrainingScene& scene, Network& network, double feature_scale, const Splats& splats,
                       double near) {
  SplatCheck c;
  if (o.hold_out <= 0) {
    c.kept = "splats", c.why = "no held-out check (--hold-out 0)";
  } else {
    const std::vector<HeldOutScore> base = ScoreHeldOutPatches(scene, o.hold_out, network, network, feature_scale);
    const int n = static_cast<int>(scene.views.size());
    double sum = 0;
    int64_t count = 0;
    for (int k = 0; k < n; ++k) {
      const TrainingView& view = scene.views[k];
      const SplatView r = RenderSplatView(splats, view.camera, view.cam_from_world, 0.5 * RayRange(view).first, Background(scene));
      const torch::Tensor image = ToFloatImage(ViewImage(view)).contiguous();
      const auto pixel = image.accessor<float, 3>();
      const cv::Rect patch = HeldOutPatch(k, n, view.camera.width, view.camera.height, o.hold_out);
      double se = 0;
      int64_t m = 0;
      for (int y = patch.y; y < patch.y + patch.height; y += 2)
        for (int x = patch.x; x < patch.x + patch.width; x += 2, ++m)
          for (int ch = 0; ch < 3; ++ch) {
            const double d = std::clamp(r.rgb.at<cv::Vec3f>(y, x)[ch], 0.0f, 1.0f) - pixel[ch][y][x];
            se += d * d / 3;
          }
      sum += se, count += m;
      const double psnr = -10 * std::log10(se / std::max<int64_t>(m, 1));
      c.table.push_back({{"view", view.name}, {"pixels", m}, {"network_psnr", base[k].base_psnr}, {"splats_psnr", psnr}});
      std::printf("finetune: held-out patch %-16s %6lld px  network %6.2f dB  splats %6.2f dB\n", view.name.c_str(), static_cast<long long>(m),
                  base[k].base_psnr, psnr);
    }
    const double network_psnr = base.back().base_psnr, splats_psnr = -10 * std::log10(sum / std::max<int64_t>(count, 1));
    c.kept = splats_psnr >= network_psnr ? "splats" : "base";
    char line[96];
    std::snprintf(line, sizeof line, "held-out patches: splats %.2f dB, network %.2f dB", splats_psnr, network_psnr);
    c.why = line;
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
  const SplatSeedOptions seed_options;
  SplatFitOptions fit;
  fit.steps = o.steps, fit.seed = o.seed, fit.background = Background(scene);
  // A fit with other settings, views or base weights is not continued but replaced.
  const fs::path dir = ws.SplatsDir();
  json views = json::array();
  for (const TrainingView& v : scene.views) views.push_back(v.name);
  const json settings = {{"base_digest", DigestFile(base)}, {"seed", o.seed}, {"hold_out", o.hold_out}, {"views", views},
                         {"feature_scale", infer.feature_scale}, {"resolution", infer.resolution}};
  const fs::path settings_path = splats_layout::Settings(dir);
  if (fs::exists(settings_path) && json::parse(ReadFile(settings_path), nullptr, false) != settings) {
    std::printf("finetune: settings, views or base weights changed; starting the splats over\n");
    fs::remove_all(dir);
  }
  fs::create_directories(dir);
  WriteFileAtomic(settings_path, settings.dump(2) + "\n");

  // The seed and its views, computed once (the network's renders are most of a 1k-step fit's time).
  std::vector<FitView> fit_views;
  SplatFitState state;
  const fs::path seed_path = splats_layout::Seed(dir), latest = splats_layout::Latest(dir);
  double seed_seconds = 0;
  if (fs::exists(seed_path) && fs::exists(latest)) {
    fit_views = GetFitViews(LoadCheckpoint(seed_path), seed_path.string());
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
  if (seed_seconds == 0 && fs::exists(seed_path)) seed_seconds = LoadCheckpoint(seed_path).meta.value("seconds", 0.0);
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
  const SplatCheck check = CheckSplats(o, scene, network, infer.feature_scale, state.splats, 0.5 * near);
  json params = RecordParams(FinetuneRecord::Of(o));
  params["base"] = base;
  params["kept"] = check.kept;
  params["splats"] = state.splats.size();
  params["seed_seconds"] = seed_seconds;
  if (seconds_per_1k > 0) params["seconds_per_1k_steps"] = seconds_per_1k;
  if (!check.table.empty()) params["held_out_check"] = check.table;
  StageRecord record = DoneRecord(ws, params, {{base, settings["base_digest"]}}, {latest}, start.timer);
  record.message = Msg() << "kept the " << (check.kept == "base" ? "network (no splats)" : "splats") << "; " << check.why;
  ws.WriteStage(StageName::kFinetune, record);
  std::printf("finetune: %s\n", record.message.c_str());
}

}  // namespace sparsenvs
