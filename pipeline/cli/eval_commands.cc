// The commands that score weights on evaluation scenes: eval-llff, eval-blender, bench, model-info.
#include <boost/program_options.hpp>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "io/check.h"
#include "pipeline/cli/commands.h"
#include "pipeline/cli/option_groups.h"
#include "pipeline/cli/run_command.h"
#include "pipeline/eval/bench.h"
#include "pipeline/eval/evaluate.h"
#include "pipeline/eval/model_info.h"

namespace sparsenvs::cli {

namespace {

void BindEval(po::options_description& d, EvalOptions* o) {
  Flags(d)
      .Required("scene", &o->scene, "scene folder")
      .Optional("out", &o->out, "output folder (default eval/<protocol>_<scene>)")
      .Value("max-views", &o->max_views, "render only the first N test views (0: all, the protocol)")
      .Value("protocol", &o->sources,
             "each test view's sources: nearest3 (its own 3 nearest views), sparse3 or sparse2 (the same 3 or 2 for every view, "
             "spread over the capture: the sparse-input protocol)");
  AddCheckpoint(d, &o->checkpoint);
  AddSamples(d, &o->coarse_samples, &o->fine_samples);
  AddSurfaceSampling(d, &o->surface_samples, &o->surface_context, &o->surface_scale);
  AddFeatureScale(d, &o->feature_scale);
  AddRays(d, &o->render_scale, &o->mirror_average, &o->chunk_rays);
  Flags(d).Value("depth-points", &o->depth_points,
                 "score the rendered depth at the points of a many-photo reconstruction: auto (SCENE/sparse/0, which prepare "
                 "writes, when there), off, or a COLMAP model folder; median AbsRel and the share within 10 % in metrics.json");
}

void PrintEval(const EvalSummary& s) {
  std::printf("eval: %d views, PSNR %.2f dB, SSIM %.3f, %.1f s per view (%.0f rays/s); wrote %s/metrics.json\n", s.views, s.psnr,
              s.ssim, s.seconds_per_view, s.rays_per_second, s.out.c_str());
  if (s.depth_points > 0)
    std::printf("eval: depth at %d points of the reconstruction: median AbsRel %.4f, %.1f %% within 10 %%\n", s.depth_points,
                s.depth_median_abs_rel, 100 * s.depth_within_10_percent);
}

}  // namespace

constexpr char kEvalLlffSummary[] =
    "Evaluate on an LLFF scene per the protocol of docs/design.md §5: images_8, test views index % 8 == 0, sources the 3 nearest remaining "
    "views by camera-centre distance; with --protocol sparse3 / sparse2 the same sources for every test view, those of the remaining "
    "views at round(linspace(0, n-1, 3 or 2)). Writes per-view PNGs, metrics.json (with the sources) and per_view.csv.";
int EvalLlffCommand(const std::vector<std::string>& args) {
  return RunCommand<EvalOptions>(
      "eval-llff", kEvalLlffSummary, args, [](po::options_description& d, EvalOptions* o) { o->protocol = "llff", BindEval(d, o); },
      [](const EvalOptions& o) { PrintEval(Evaluate(o)); });
}

constexpr char kEvalBlenderSummary[] =
    "Evaluate on a Blender scene per the protocol of docs/design.md §5: 400 x 400 on white, the test views of transforms_test.json, sources "
    "the 3 train views nearest in viewing direction; with --protocol sparse3 / sparse2 the same sources for every test view, the first 3 or "
    "2 of DietNeRF's fixed frames (train r_26, r_86, r_2). Writes per-view PNGs, metrics.json (with the sources) and per_view.csv.";
int EvalBlenderCommand(const std::vector<std::string>& args) {
  return RunCommand<EvalOptions>(
      "eval-blender", kEvalBlenderSummary, args, [](po::options_description& d, EvalOptions* o) { o->protocol = "blender", BindEval(d, o); },
      [](const EvalOptions& o) { PrintEval(Evaluate(o)); });
}

namespace {

std::string BenchSummary() {
  return "Speed against error: the evaluation protocol's first --views test views under the baseline (the checkpoint's "
         "samples, exact savings on, approximations off) and under each --sweep / --config, in one process. Writes "
         "bench.csv (with speed-up and PSNR change against the baseline, and the matmul GFLOP/s measured before each "
         "configuration, with its seconds scaled to a 100 GFLOP/s machine), bench.png and profile.csv. Keys:" +
         BenchKeysHelp();
}

}  // namespace
int BenchCommand(const std::vector<std::string>& args) {
  return RunCommand<BenchOptions>(
      "bench", BenchSummary(), args,
      [](po::options_description& d, BenchOptions* o) {
        Flags(d)
            .Required("scene", &o->scene, "LLFF or Blender evaluation scene folder")
            .Optional("protocol", &o->protocol, "llff | blender (default: llff when the folder has poses_bounds.npy)")
            .Optional("out", &o->out, "output folder (default bench/<scene>)")
            .Value("views", &o->views, "test views per configuration")
            .Repeated("sweep", &o->sweeps, "key=v1,v2,...: one configuration per value (repeatable)")
            .Repeated("config", &o->configs, "\"key=v;key=v\": one configuration (repeatable)");
        AddCheckpoint(d, &o->checkpoint);
      },
      [](const BenchOptions& o) {
        const std::string out = Bench(o);  // before "wrote": a failed bench prints nothing on stdout
        std::cout << "bench: wrote " << out << "/bench.csv\n";
      });
}

constexpr char kModelInfoSummary[] =
    "Print the network configuration, parameters per module and forward FLOPs per ray per component (feature net "
    "per source image), for --views sources of --width x --height.";
int ModelInfoCommand(const std::vector<std::string>& args) {
  return RunCommand<ModelInfoOptions>(
      "model-info", kModelInfoSummary, args,
      [](po::options_description& d, ModelInfoOptions* o) {
        AddCheckpoint(d, &o->checkpoint);
        Flags(d)
            .Switch("built-in", &o->built_in, "describe the built-in configuration (random weights) instead")
            .Value("views", &o->views, "source views")
            .Value("width", &o->width, "source image width")
            .Value("height", &o->height, "source image height");
      },
      [](const ModelInfoOptions& o) { std::cout << ModelInfo(o); });
}

}  // namespace sparsenvs::cli
