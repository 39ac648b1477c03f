#include "pipeline/eval/evaluate.h"

#include <chrono>
#include <nlohmann/json.hpp>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "pipeline/common/metrics.h"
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

json MetricsJson(const EvalOptions& o, const Checkpoint& checkpoint, const TrainingScene& data, const RenderOptions& render,
                 const std::vector<std::string>& fixed_sources, const EvalSummary& summary, const json& per_view) {
  return {{"protocol", o.protocol},
          {"source_protocol", o.sources},
          {"fixed_sources", fixed_sources},
          {"scene", o.scene},
          {"checkpoint", o.checkpoint},
          {"checkpoint_step", checkpoint.meta.value("step", 0)},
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
  // The fixed sources are chosen (or refused) before anything is written.
  std::vector<std::string> fixed_sources;
  if (config.fixed_sources)
    for (int i : protocol.FixedSources(config.source_views)) fixed_sources.push_back(data.views[i].name);
  const std::string suffix = config.fixed_sources ? "_" + o.sources : "";
  const fs::path out = o.out.empty() ? fs::path("eval") / (o.protocol + "_" + data.name + suffix) : fs::path(o.out);
  fs::create_directories(out / "views");
  std::ostringstream csv;
  csv << "view,sources,psnr,ssim,seconds,rays_per_second,samples_per_ray\n";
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
        << r.samples_per_ray << "\n";
    per_view.push_back({{"view", r.name}, {"sources", names}, {"psnr", r.psnr}, {"ssim", r.ssim}, {"seconds", r.seconds},
                        {"samples_per_ray", r.samples_per_ray}});
    std::printf("eval: %s psnr %.2f ssim %.3f (%.1f s)\n", r.name.c_str(), r.psnr, r.ssim, r.seconds);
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
  WriteFileAtomic(out / "per_view.csv", csv.str());
  WriteFileAtomic(out / "metrics.json", MetricsJson(o, checkpoint, data, config.render, fixed_sources, summary, per_view).dump(2) + "\n");
  return summary;
}

}  // namespace sparsenvs
