#include "pipeline/evaluate.h"

#include <chrono>
#include <nlohmann/json.hpp>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "io/transforms_json.h"
#include "pipeline/checkpoint.h"
#include "pipeline/metrics.h"
#include "pipeline/render_image.h"
#include "pipeline/training_data.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

void EvalOptions::Check() const {
  if (scene.empty()) throw Error("missing --scene");
  if (protocol != "llff" && protocol != "blender") throw Error(Msg() << "unknown protocol '" << protocol << "'");
  if (checkpoint.empty()) throw Error("missing --checkpoint");
  if (max_views < 0 || chunk_rays < 1) throw Error("--max-views must be >= 0 and --chunk-rays >= 1");
}

EvalSummary Evaluate(const EvalOptions& o) {
  const Checkpoint checkpoint = LoadCheckpoint(o.checkpoint);
  Network network = NetworkFromCheckpoint(checkpoint, o.checkpoint);
  network->eval();
  const bool llff = o.protocol == "llff";
  const Scene scene = llff ? LoadLlffScene(o.scene, 8) : LoadBlenderScene(o.scene, 400);
  const TrainingScene data = MakeTrainingScene(scene, fs::path(o.scene).filename().string(), llff ? 100000 : 400);
  std::vector<int> test, train;
  for (size_t i = 0; i < data.views.size(); ++i) (data.views[i].split == "test" ? test : train).push_back(static_cast<int>(i));
  if (o.max_views > 0 && static_cast<int>(test.size()) > o.max_views) test.resize(o.max_views);
  const fs::path out = o.out.empty() ? fs::path("eval") / (o.protocol + "_" + data.name) : fs::path(o.out);
  fs::create_directories(out / "views");

  RenderOptions render;
  render.coarse_samples = o.coarse_samples > 0 ? o.coarse_samples : checkpoint.config.coarse_samples;
  render.fine_samples = o.fine_samples >= 0 ? o.fine_samples : checkpoint.config.fine_samples;
  render.inverse_depth = llff;
  std::ostringstream csv;
  csv << "view,sources,psnr,ssim,seconds,rays_per_second\n";
  EvalSummary summary;
  json per_view = json::array();
  double seconds_total = 0;
  for (int t : test) {
    const auto start = std::chrono::steady_clock::now();
    const std::vector<int> sources = NearestViews(data, t, train, 3);
    const TrainingView& view = data.views[t];
    const SourceViews s = [&] {
      torch::NoGradGuard no_grad;
      return EncodeSources(network, data, sources);
    }();
    const auto [near, far] = llff ? RayRange(view) : std::pair<double, double>{view.near, view.far};
    const RenderedImage image = RenderImage(network, s, view.tensors, data.width(), data.height(), near, far, render, o.chunk_rays);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const cv::Mat truth = TensorToImage(ToFloatImage(view.image));
    const double psnr = Psnr(image.rgb, truth), ssim = Ssim(image.rgb, truth);
    const std::string stem = fs::path(view.name).stem().string();
    SaveImageRgb(out / "views" / (stem + "_render.png"), image.rgb);
    SaveImageRgb(out / "views" / (stem + "_truth.png"), truth);
    SaveImageRgb(out / "views" / (stem + "_depth.png"), ColouriseDepth(image.depth, near, far));
    std::string names;
    for (int i : sources) names += (names.empty() ? "" : " ") + data.views[i].name;
    const double rays_per_second = data.width() * data.height() / seconds;
    csv << view.name << "," << names << "," << psnr << "," << ssim << "," << seconds << "," << rays_per_second << "\n";
    per_view.push_back({{"view", view.name}, {"sources", names}, {"psnr", psnr}, {"ssim", ssim}, {"seconds", seconds}});
    std::printf("eval: %s psnr %.2f ssim %.3f (%.1f s)\n", view.name.c_str(), psnr, ssim, seconds);
    std::fflush(stdout);
    summary.psnr += psnr;
    summary.ssim += ssim;
    seconds_total += seconds;
    ++summary.views;
  }
  SNV_CHECK_GT(summary.views, 0);
  summary.psnr /= summary.views;
  summary.ssim /= summary.views;
  summary.seconds_per_view = seconds_total / summary.views;
  summary.rays_per_second = data.width() * data.height() / summary.seconds_per_view;
  summary.out = out.string();
  const json metrics = {{"protocol", o.protocol},
                        {"scene", o.scene},
                        {"checkpoint", o.checkpoint},
                        {"checkpoint_step", checkpoint.meta.value("step", 0)},
                        {"complete_protocol", o.max_views == 0},
                        {"resolution", {data.width(), data.height()}},
                        {"coarse_samples", render.coarse_samples},
                        {"fine_samples", render.fine_samples},
                        {"views", summary.views},
                        {"psnr", summary.psnr},
                        {"ssim", summary.ssim},
                        {"seconds_per_view", summary.seconds_per_view},
                        {"rays_per_second", summary.rays_per_second},
                        {"per_view", per_view}};
  WriteFileAtomic(out / "per_view.csv", csv.str());
  WriteFileAtomic(out / "metrics.json", metrics.dump(2) + "\n");
  return summary;
}

}  // namespace sparsenvs
