#include "pipeline/eval/evaluate.h"

#include <chrono>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "pipeline/common/metrics.h"
#include "pipeline/eval/depth_points.h"
#include "pipeline/eval/protocol.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/render_image.h"
#include "pipeline/render/training_data.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

void EvalOptions::Check() const {
  if (scene.empty()) throw Error("missing --scene");
  if (protocol != "llff" && protocol != "blender") throw Error(Msg() << "unknown protocol '" << protocol << "'");
  ParseSourceProtocol(sources);
  if (checkpoint.empty()) throw Error("missing --checkpoint");
  if (max_views < 0 || chunk_rays < 1) throw Error("--max-views must be >= 0 and --chunk-rays >= 1");
  if (!(render_scale > 0 && render_scale <= 1)) throw Error("--render-scale must be in (0, 1]");
  if (!(feature_scale > 0 && feature_scale <= 4)) throw Error("--feature-scale must be in (0, 4]");
  CheckSurfaceSampling(surface_samples, surface_context, surface_scale);
  CheckSampleCounts(coarse_samples, fine_samples);
  if (depth_points.empty()) throw Error("--depth-points must be auto, off or a COLMAP model folder");
}

namespace {

// The protocol configuration the options ask for; sample counts 0 / -1 are the checkpoint's own.
ViewConfig ConfigOf(const EvalOptions& o, const Checkpoint& checkpoint, bool llff) {
  ViewConfig config;
  config.render.coarse_samples = o.coarse_samples > 0 ? o.coarse_samples : checkpoint.config.coarse_samples;
  config.render.fine_samples = o.fine_samples >= 0 ? o.fine_samples : checkpoint.config.fine_samples;
  config.render.inverse_depth = llff;
  const SourceProtocol sources = ParseSourceProtocol(o.sources);
  config.source_views = sources.count();
  config.fixed_sources = sources.fixed();
  config.chunk_rays = o.chunk_rays;
  config.render_scale = o.render_scale;
  config.feature_scale = o.feature_scale;
  config.mirror_average = o.mirror_average;
  config.render.surface_samples = o.surface_samples;
  config.render.surface_context = o.surface_context;
  config.guide.scale = o.surface_scale;
  return config;
}

// views/<stem>_render.png, _truth.png and _depth.png.
void SaveViewImages(const fs::path& out, const ViewResult& r) {
  const std::string stem = fs::path(r.name).stem().string();
  SaveImageRgb(out / "views" / (stem + "_render.png"), r.rgb);
  SaveImageRgb(out / "views" / (stem + "_truth.png"), r.truth);
  SaveImageRgb(out / "views" / (stem + "_depth.png"), ColouriseDepth(r.depth, r.near, r.far));
}

// The reference the options name (EvalOptions::depth_points), read and scaled to the scene before
// anything is written; none for "off", or for "auto" without a usable <scene>/sparse/0 (a notice
// says why when there is one). A folder named explicitly must be usable.
std::optional<DepthReference> LoadDepthReference(const EvalOptions& o, const TrainingScene& data) {
  if (o.depth_points == "off") return std::nullopt;
  const bool automatic = o.depth_points == "auto";
  const fs::path dir = automatic ? fs::path(o.scene) / "sparse" / "0" : fs::path(o.depth_points);
  if (automatic && !fs::is_directory(dir)) return std::nullopt;
  if (!fs::is_directory(dir)) throw Error(Msg() << dir.string() << ": --depth-points names no folder");
  std::vector<std::pair<std::string, Rigid3>> views;
  for (const TrainingView& v : data.views) views.emplace_back(v.name, v.cam_from_world);
  try {
    return MakeDepthReference(ReadColmapModel(dir), views, dir.string());
  } catch (const Error& e) {
    if (!automatic) throw;
    std::fprintf(stderr, "eval: notice: the depth is not scored: %s\n", e.what());
    return std::nullopt;
  }
}

json DepthJson(const DepthScore& s) {
  return {{"points", s.points}, {"median_abs_rel", s.median_abs_rel}, {"within_10_percent", s.within_10_percent}};
}

json MetricsJson(const EvalOptions& o, const Checkpoint& checkpoint, const TrainingScene& data, const RenderOptions& render,
                 const std::vector<std::string>& fixed_sources, const EvalSummary& summary, const json& per_view) {
  return {{"protocol", o.protocol},
          {"source_protocol", o.sources},
          {"fixed_sources", fixed_sources},
          {"scene", o.scene},
          {"checkpoint", o.checkpoint},
          {"checkpoint_step", CheckpointStep(checkpoint.meta)},
          {"checkpoint_weights", WeightsProvenance(checkpoint)},
          {"complete_protocol", o.max_views == 0},
          {"resolution", {data.width(), data.height()}},
          {"coarse_samples", render.coarse_samples},
          {"fine_samples", render.fine_samples},
          {"surface_samples", render.surface_samples},
          {"surface_context", render.surface_context},
          {"surface_scale", o.surface_scale},
          {"render_scale", o.render_scale},
          {"feature_scale", o.feature_scale},
          {"mirror_average", o.mirror_average},
          {"views", summary.views},
          {"psnr", summary.psnr},
          {"ssim", summary.ssim},
          {"seconds_per_view", summary.seconds_per_view},
          {"rays_per_second", summary.rays_per_second},
          {"per_view", per_view}};
}

}  // namespace

EvalSummary Evaluate(const EvalOptions& o) {
  const std::string weights = LocateWeights(o.checkpoint);
  const Checkpoint checkpoint = LoadCheckpoint(weights);
  Network network = NetworkFromCheckpoint(checkpoint, weights);
  network->eval();
  ProtocolScene protocol = LoadProtocolScene(o.scene, o.protocol);
  const TrainingScene& data = protocol.data;
  std::vector<int>& test = protocol.test;
  if (o.max_views > 0 && static_cast<int>(test.size()) > o.max_views) test.resize(o.max_views);
  const ViewConfig config = ConfigOf(o, checkpoint, protocol.llff);
  const std::optional<DepthReference> depth_reference = LoadDepthReference(o, data);
  // The fixed sources are chosen (or refused) before anything is written.
  std::vector<std::string> fixed_sources;
  if (config.fixed_sources)
    for (int i : protocol.FixedSources(config.source_views)) fixed_sources.push_back(data.views[i].name);
  const std::string suffix = config.fixed_sources ? "_" + o.sources : "";
  const fs::path out = o.out.empty() ? fs::path("eval") / (o.protocol + "_" + data.name + suffix) : fs::path(o.out);
  fs::create_directories(out / "views");
  std::ostringstream csv;
  csv << "view,sources,psnr,ssim,seconds,rays_per_second,samples_per_ray" << (depth_reference ? ",depth_points,depth_median_abs_rel,depth_within_10_percent" : "")
      << "\n";
  std::vector<DepthScore> depth_scores;
  EvalSummary summary;
  json per_view = json::array();
  double seconds_total = 0;
  FeatureCache cache;
  for (int t : test) {
    const ViewResult r = RenderTarget(network, data, t, protocol.Sources(t, config), config, &cache);
    SaveViewImages(out, r);
    std::string names;
    for (int i : r.sources) names += (names.empty() ? "" : " ") + data.views[i].name;
    const double rays_per_second = data.width() * data.height() / r.seconds;
    csv << r.name << "," << names << "," << r.psnr << "," << r.ssim << "," << r.seconds << "," << rays_per_second << ","
        << r.samples_per_ray;
    per_view.push_back({{"view", r.name}, {"sources", names}, {"psnr", r.psnr}, {"ssim", r.ssim}, {"seconds", r.seconds},
                        {"samples_per_ray", r.samples_per_ray}});
    std::string depth_note;
    if (depth_reference) {
      const DepthScore& d = depth_scores.emplace_back(ScoreDepth(*depth_reference, r.name, r.depth));
      csv << "," << d.points << "," << d.median_abs_rel << "," << d.within_10_percent;
      per_view.back()["depth"] = DepthJson(d);
      depth_note = Msg() << ", depth AbsRel " << d.median_abs_rel << " at " << d.points << " points";
    }
    csv << "\n";
    std::printf("eval: %s psnr %.2f ssim %.3f%s (%.1f s)\n", r.name.c_str(), r.psnr, r.ssim, depth_note.c_str(), r.seconds);
    std::fflush(stdout);
    summary.psnr += r.psnr;
    summary.ssim += r.ssim;
    seconds_total += r.seconds;
    ++summary.views;
  }
  SNV_CHECK_GT(summary.views, 0);
  summary.psnr /= summary.views;
  summary.ssim /= summary.views;
  summary.seconds_per_view = seconds_total / summary.views;
  summary.rays_per_second = data.width() * data.height() / summary.seconds_per_view;
  summary.out = out.string();
  json metrics = MetricsJson(o, checkpoint, data, config.render, fixed_sources, summary, per_view);
  if (depth_reference) {
    const DepthScore pooled = PoolDepthScores(depth_scores);
    summary.depth_points = pooled.points;
    summary.depth_median_abs_rel = pooled.median_abs_rel;
    summary.depth_within_10_percent = pooled.within_10_percent;
    metrics["depth"] = DepthJson(pooled);
    metrics["depth"]["reference"] = depth_reference->origin;
    metrics["depth"]["reference_views"] = depth_reference->shared_views;
    metrics["depth"]["scale"] = depth_reference->scale;
  }
  WriteFileAtomic(out / "per_view.csv", csv.str());
  WriteFileAtomic(out / "metrics.json", metrics.dump(2) + "\n");
  return summary;
}

}  // namespace sparsenvs
