// The stages of a workspace after sfm, and the pipeline that chains them: infer, finetune, render,
// eval, run.
#include <boost/program_options.hpp>
#include <cstdio>
#include <iostream>
#include <unistd.h>
#include <string>
#include <vector>

#include "io/atomic_file.h"
#include "io/check.h"
#include "pipeline/cli/commands.h"
#include "pipeline/cli/option_groups.h"
#include "pipeline/cli/run_command.h"
#include "pipeline/stages/eval_stage.h"
#include "pipeline/stages/finetune.h"
#include "pipeline/stages/splat_bench.h"
#include "pipeline/stages/infer.h"
#include "pipeline/stages/render_stage.h"
#include "pipeline/stages/run.h"

namespace sparsenvs::cli {

namespace {

// --json: while the command runs, what it prints goes to stderr; then metrics.json alone to stdout,
// for scripts. Restores stdout however the command ends.
class JsonOutput {
 public:
  explicit JsonOutput(bool enabled) {
    if (!enabled) return;
    std::fflush(stdout);
    saved_ = ::dup(STDOUT_FILENO);
    if (saved_ >= 0) ::dup2(STDERR_FILENO, STDOUT_FILENO);
  }
  ~JsonOutput() { Restore(); }
  void Print(const std::filesystem::path& metrics) {
    if (saved_ < 0) return;
    Restore();
    std::fputs(ReadFile(metrics).c_str(), stdout);
    std::fflush(stdout);
  }

 private:
  void Restore() {
    if (saved_ < 0) return;
    std::fflush(stdout);
    ::dup2(saved_, STDOUT_FILENO);
    ::close(saved_);
    saved_ = -1;
  }
  int saved_ = -1;
};

}  // namespace

int InferCommand(const std::vector<std::string>& args) {
  return RunCommand<InferOptions>(
      "infer",
      "Choose the weights for a workspace and compute each source view's feature map once (ws/model/features.ckpt) at the "
      "working resolution.",
      args,
      [](po::options_description& d, InferOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace with a scene (after normalize or import)");
        AddInferGroup(d, o);
      },
      [](const InferOptions& o) { Infer(o); });
}

int FinetuneCommand(const std::vector<std::string>& args) {
  return RunCommand<FinetuneOptions>(
      "finetune",
      "Fine-tune the infer stage's weights on the workspace's source views (each in turn the target of the others) into "
      "ws/model/finetune/, or (--method splats) fit 3D Gaussians seeded by the network into ws/model/splats/; killed and rerun, "
      "it continues from its last checkpoint; rerun with more --steps to go on.",
      args,
      [](po::options_description& d, FinetuneOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace after infer");
        AddStepThreads(d, &o->step_threads);
        Flags(d)
            .Value("method", &o->method,
                "network (the weights), or splats (3D Gaussians seeded from the network's depth, fitted to the photos and to the "
                "network's renders between them; of the options below only --steps, --hold-out, --keep, --checkpoint-every and --seed apply)")
            .Value("steps", &o->steps, "total steps (e.g. 1000, 10000, 30000)")
            .Value("splat-pseudo-views", &o->splat_pseudo_views, "splats: views of the camera path through the sources the network renders for the fit")
            .Value("splat-pseudo-share", &o->splat_pseudo_share, "splats: share of the steps on those views")
            .Value("splat-pseudo-weight", &o->splat_pseudo_weight, "splats: weight of their loss")
            .Value("splat-depth-weight", &o->splat_depth_weight, "splats: weight of holding the depth to the network's on those views")
            .Value("splat-render-scale", &o->splat_render_scale, "splats: the scale at which the network renders the seeds and those views")
            .Value("batch-rays", &o->batch_rays, "rays per step")
            .Value("lr", &o->lr, "learning rate (decays to a tenth at the last step)")
            .Switch("freeze-features", &o->freeze_features,
                "keep the feature net's weights; train only view fusion, ray attention and the density and colour heads")
            .Switch("adam-from-base", &o->adam_from_base,
                "start Adam from the moments saved with the base weights (a training checkpoint) instead of afresh")
            .Optional("learn", &o->learn,
                "only these modules learn, comma-separated (color_in,color_mlp: the colour head), or all; without feature_net its maps "
                "are kept as with --freeze-features (default: all, but only the colour head with three views or fewer)")
            .Value("hold-out", &o->hold_out,
                "side of the patch of each view held out of the loss (a fraction of its width and height); the fine-tuned weights are "
                "kept only if they render those patches no worse than the base weights (0: no patch, no check)")
            .Value("keep", &o->keep, "which weights later stages use: auto (as the held-out check says), finetuned or base")
            .Value("depth-rays", &o->depth_rays, "rays per step through the sfm model's points")
            .Value("depth-weight", &o->depth_weight, "weight of their depth error beside the colour loss (0: no depth from points)")
            .Value("unseen-rays", &o->unseen_rays,
                "rays per step (4x4 patches) from poses between and around the sources, rendered from the views nearest them")
            .Value("anchor-weight", &o->anchor_weight, "weight of holding their colours to what the base weights render there")
            .Value("smooth-weight", &o->smooth_weight, "weight of their depth smoothness in a patch")
            .Value("checkpoint-every", &o->checkpoint_every, "steps between checkpoints")
            .Value("seed", &o->seed, "random seed");
      },
      [](const FinetuneOptions& o) { Finetune(o); });
}

int BenchSplatsCommand(const std::vector<std::string>& args) {
  return RunCommand<SplatBenchOptions>(
      "bench-splats",
      "The splat rasteriser's speed on the workspace's splats (finetune --method splats): frames per second at 504 and 1008 "
      "pixels on the longer side, forward and forward + backward, per instruction set, with the matmul GFLOP/s; CSV.",
      args,
      [](po::options_description& d, SplatBenchOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace with splats");
        Flags(d)
            .Optional("out", &o->out, "CSV file (default <workspace>/bench/splats.csv)")
            .Value("repeats", &o->repeats, "timed renders per row (the median is written)");
      },
      [](const SplatBenchOptions& o) {
        const std::string csv = BenchSplats(o);
        std::printf("bench-splats: wrote %s\n", csv.c_str());
      });
}

int RenderStageCommand(const std::vector<std::string>& args) {
  return RunCommand<RenderStageOptions>(
      "render",
      "Render the target views (held-out photos, or each source view from the others) as PNG stills with colour-mapped "
      "depth, and a camera path (spiral or orbit) as MP4 through ffmpeg or as a GIF, into ws/renders/.",
      args,
      [](po::options_description& d, RenderStageOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace after infer");
        AddRenderGroup(d, o);
        Flags(d)
            .Optional("cameras", &o->cameras,
                "render these cameras instead (transforms.json, nerfstudio camera_path.json or cameras.json; poses in the frame "
                "`export --format transforms` writes) into renders/<name>/")
            .Optional("name", &o->cameras_name, "folder name for --cameras (default: the file's stem)")
            .Optional("frames", &o->frames, "with --cameras, only these frames: A:B[:STEP] as a Python slice (B excluded), e.g. 0:148:4");
      },
      [](const RenderStageOptions& o) { RenderStage(o); });
}

int EvalStageCommand(const std::vector<std::string>& args) {
  return RunCommand<EvalStageOptions>(
      "eval",
      "PSNR and SSIM (LPIPS with --lpips) of the rendered target views against their photos; writes ws/metrics/metrics.json, "
      "per_view.csv and report.html.",
      args,
      [](po::options_description& d, EvalStageOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace after render");
        AddEvalGroup(d, o);
        Flags(d)
            .Switch("json", &o->json, "print metrics.json to stdout (the progress lines go to stderr)");
      },
      [](const EvalStageOptions& o) {
        JsonOutput json(o.json);
        EvalStage(o);
        json.Print(metrics_layout::Json(Workspace(o.workspace).MetricsDir()));
      });
}

int RunPipelineCommand(const std::vector<std::string>& args) {
  return RunCommand<RunOptions>(
      "run",
      "Photos to novel views: sfm -> register (--holdout) -> normalize -> infer -> finetune (--finetune N) -> render -> "
      "eval. Stages whose inputs and options are unchanged are skipped; --from STAGE reruns from a stage, --only STAGE runs one.",
      args,
      [](po::options_description& d, RunOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace folder (created if missing)");
        Flags(d)
            .Optional("images", &o->images, "folder of 2-3 photos")
            .Optional("input-video", &o->sfm.input_video,
                "a video instead of --images: its sharpest frame in each of --video-frames equal spans of time, into "
                "<workspace>/input_frames/")
            .Value("video-frames", &o->sfm.video_frames, "how many frames of --input-video")
            .Optional("holdout", &o->holdout, "folder of further photos to register and evaluate against")
            .Value("finetune", &o->finetune_steps, "fine-tuning steps (0: none; the fine-tune's other settings are its defaults)")
            .Value("finetune-method", &o->finetune.method, "what --finetune fits: network or splats (finetune --method)")
            .Optional("from", &o->from, "rerun from this stage on")
            .Optional("only", &o->only, "run only this stage")
            .Switch("force", &o->force, "rerun every stage (and replace another run's photos)")
            .Switch("json", &o->json, "print metrics.json to stdout at the end (the stages' lines go to stderr)");
        AddSfmGroup(d, &o->sfm);
        AddInferGroup(d, &o->infer);
        AddRenderGroup(d, &o->render);
        AddEvalGroup(d, &o->eval);
      },
      [](const RunOptions& o) {
        JsonOutput json(o.json);
        RunPipeline(o);
        json.Print(metrics_layout::Json(Workspace(o.workspace).MetricsDir()));
      });
}

}  // namespace sparsenvs::cli
