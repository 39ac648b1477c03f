#include "pipeline/cli/commands.h"

#include <boost/program_options.hpp>
#include <iomanip>
#include <iostream>
#include <optional>
#include <type_traits>
#include <unistd.h>

#include "io/atomic_file.h"

#include "io/check.h"
#include "model/blas.h"
#include "pipeline/cli/option_groups.h"
#include "pipeline/common/photos.h"
#include "pipeline/common/stage.h"
#include "pipeline/datagen/synth.h"
#include "pipeline/eval/bench.h"
#include "pipeline/eval/evaluate.h"
#include "pipeline/eval/model_info.h"
#include "pipeline/nvs/eval_stage.h"
#include "pipeline/nvs/finetune.h"
#include "pipeline/nvs/infer.h"
#include "pipeline/nvs/render_stage.h"
#include "pipeline/nvs/run.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/sfm/export.h"
#include "pipeline/sfm/import.h"
#include "pipeline/sfm/normalize.h"
#include "pipeline/sfm/pose_error.h"
#include "pipeline/sfm/prepare.h"
#include "pipeline/sfm/register.h"
#include "pipeline/sfm/sfm.h"
#include "pipeline/train/average.h"
#include "pipeline/train/grow.h"
#include "pipeline/train/train.h"
#include "sparsenvs/version.h"

namespace sparsenvs {
namespace po = boost::program_options;
using namespace cli;
namespace {

constexpr int kUsageError = 2;

template <typename T, typename = void>
struct HasWorkspace : std::false_type {};
template <typename T>
struct HasWorkspace<T, std::void_t<decltype(std::declval<T>().workspace)>> : std::true_type {};

// Parses `args` into `options` through `bind`, handles --help, runs options.Check(), then `run`.
// User errors become one line on stderr and exit status 1; bad usage exits with 2.
template <typename Options, typename Bind, typename Run>
int RunCommand(const char* name, const std::string& summary, const std::vector<std::string>& args, Bind bind, Run run) {
  Options options;
  po::options_description desc("Options");
  desc.add_options()("help,h", "show this help");
  bind(desc, &options);
  po::variables_map vm;
  try {
    po::store(po::command_line_parser(args).options(desc).run(), vm);
    if (vm.count("help")) {
      std::cout << "Usage: sparsenvs " << name << " [options]\n\n" << summary << "\n\n" << desc << "\n";
      return 0;
    }
    po::notify(vm);
  } catch (const po::error& e) {
    std::cerr << "sparsenvs " << name << ": " << e.what() << " (see sparsenvs " << name << " --help)\n";
    return kUsageError;
  }
  try {
    options.Check();
  } catch (const Error& e) {
    std::cerr << "sparsenvs " << name << ": " << e.what() << " (see sparsenvs " << name << " --help)\n";
    return kUsageError;
  }
  try {
    // Commands on a workspace hold its lock for their whole run.
    std::optional<WorkspaceLock> lock;
    if constexpr (HasWorkspace<Options>::value) lock.emplace(Workspace(options.workspace));
    run(options);
  } catch (const Error& e) {
    std::cerr << "sparsenvs " << name << ": error: " << e.what() << "\n";
    return 1;
  } catch (const std::filesystem::filesystem_error& e) {
    std::cerr << "sparsenvs " << name << ": error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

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

// ---- one entry per command: its flags (bound to the options struct) and what it does.

void PrintImported(const Scene& scene, const std::string& workspace) {
  std::cout << "imported " << scene.views.size() << " views (" << ToString(scene.kind) << ") into " << workspace << "\n";
}

constexpr char kImportLlffSummary[] =
    "Import an LLFF scene (poses_bounds.npy + images_<factor>/) into a workspace: its images, cameras.json, "
    "poses_bounds.npy, views.json (test = every 8th view).";
int ImportLlffCommand(const std::vector<std::string>& args) {
  return RunCommand<ImportLlffOptions>(
      "import-llff", kImportLlffSummary, args,
      [](po::options_description& d, ImportLlffOptions* o) {
        Flags(d)
            .Required("scene", &o->scene, "LLFF scene folder")
            .Value("factor", &o->factor, "read images_<factor>/ (1: images/)");
        AddWorkspace(d, &o->workspace, "workspace folder (created if missing)");
      },
      [](const ImportLlffOptions& o) { PrintImported(ImportLlff(o), o.workspace); });
}

constexpr char kImportBlenderSummary[] =
    "Import a Blender NeRF-synthetic scene (transforms_{train,val,test}.json): RGBA composited on white, "
    "area-downsampled to --resolution, near 2 / far 6.";
int ImportBlenderCommand(const std::vector<std::string>& args) {
  return RunCommand<ImportBlenderOptions>(
      "import-blender", kImportBlenderSummary, args,
      [](po::options_description& d, ImportBlenderOptions* o) {
        Flags(d)
            .Required("scene", &o->scene, "Blender scene folder")
            .Value("resolution", &o->resolution, "output image width in pixels");
        AddWorkspace(d, &o->workspace, "workspace folder (created if missing)");
      },
      [](const ImportBlenderOptions& o) { PrintImported(ImportBlender(o), o.workspace); });
}

constexpr char kImportTransformsSummary[] =
    "Import an instant-ngp transforms.json. The format has no depth bounds: they are derived from the camera "
    "geometry unless --near/--far are given.";
int ImportTransformsCommand(const std::vector<std::string>& args) {
  return RunCommand<ImportTransformsOptions>(
      "import-transforms", kImportTransformsSummary, args,
      [](po::options_description& d, ImportTransformsOptions* o) {
        Flags(d)
            .Required("file", &o->file, "transforms.json")
            .Value("near", &o->near, "near bound (0: derived)")
            .Value("far", &o->far, "far bound (0: derived)");
        AddWorkspace(d, &o->workspace, "workspace folder (created if missing)");
      },
      [](const ImportTransformsOptions& o) { PrintImported(ImportTransforms(o), o.workspace); });
}

constexpr char kExportSummary[] =
    "Export the workspace's cameras for other tools: colmap-txt / colmap-bin (COLMAP GUI, model_analyzer), "
    "llff (poses_bounds.npy + images_<k>/), transforms (instant-ngp, nerfstudio).";
int ExportCommand(const std::vector<std::string>& args) {
  return RunCommand<ExportOptions>(
      "export", kExportSummary, args,
      [](po::options_description& d, ExportOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace folder");
        Flags(d)
            .Required("format", &o->format, "colmap-txt | colmap-bin | llff | transforms")
            .Optional("out", &o->out, "output folder (default: <workspace>/export/<format>)");
      },
      [](const ExportOptions& o) { std::cout << "wrote " << Export(o) << "\n"; });
}

constexpr char kDownscaleSummary[] =
    "Downscale a folder of photos so that the longest side is at most --max-size, upright, EXIF kept and "
    "adjusted to the new size (so the EXIF focal prior still holds).";
int DownscaleCommand(const std::vector<std::string>& args) {
  return RunCommand<DownscaleOptions>(
      "downscale", kDownscaleSummary, args,
      [](po::options_description& d, DownscaleOptions* o) {
        Flags(d)
            .Required("images", &o->images, "folder of photos")
            .Required("out", &o->out, "output folder")
            .Value("max-size", &o->max_size, "longest side in pixels")
            .Value("jpeg-quality", &o->jpeg_quality, "JPEG quality 1..100");
      },
      [](const DownscaleOptions& o) { std::cout << "wrote " << DownscalePhotos(o).size() << " photos to " << o.out << "\n"; });
}

// --net.<field> for every NetworkConfig field.
void BindNetworkConfig(po::options_description& d, NetworkConfig* config) {
  ForEachConfigField(*config, [&](const char* name, auto& value) {
    Flags(d).Value((std::string("net.") + name).c_str(), &value, "network config (fresh runs only)");
  });
}

constexpr char kTrainSummary[] =
    "Train the generalizable model: per step a scene, a target view, 2-4 sources among its nearest views and a batch of "
    "rays. Checkpoints every N steps and on Ctrl-C; --resume continues bit for bit. fern and lego are refused. "
    "Data-parallel over several processes or machines with --world-size/--rank/--master-addr/--master-port (c10d, Gloo).";
int TrainCommand(const std::vector<std::string>& args) {
  return RunCommand<TrainOptions>(
      "train", kTrainSummary, args,
      [](po::options_description& d, TrainOptions* o) {
        Flags(d)
            .Value("data", &o->data, "folder of training scenes ('' for none)")
            .Many("scene", &o->extra_scenes, "extra scene folders (repeatable)")
            .Add("validation-scene", po::value(&o->validation_scenes)->multitoken()->default_value(o->validation_scenes, "beer"),
                 "scene folder names held back for validation (repeatable)")
            .Value("out", &o->out, "run folder: latest.ckpt, train_log.csv, training_curve.png")
            .Value("steps", &o->steps, "train until this step")
            .Switch("resume", &o->resume, "continue the run in --out")
            .Value("batch-rays", &o->batch_rays, "rays per step")
            .Value("lr", &o->lr, "initial learning rate")
            .Value("lr-end", &o->lr_end, "learning rate at --lr-decay-steps")
            .Value("lr-decay-steps", &o->lr_decay_steps, "steps of exponential decay")
            .Value("min-views", &o->min_views, "fewest source views per step")
            .Value("max-views", &o->max_views, "most source views per step")
            .Value("max-image-size", &o->max_image_size, "longest image side while training")
            .Value("data-fraction", &o->data_fraction,
                "share of the steps that draw a --data scene, the rest drawing a --scene one (0: all scenes alike)")
            .Value("mirror", &o->mirror,
                "share of the steps that see their scene in a mirror (world reflected, images flipped left to right)")
            .Value("min-samples", &o->min_samples,
                "with --max-samples: each step draws its coarse sample count from [min, max], fine in the network's ratio (0: its own "
                "counts)")
            .Value("max-samples", &o->max_samples, "see --min-samples")
            .Value("surface-samples", &o->surface_samples,
                "> 0: train the pass `render --surface-samples` uses: this many samples inside each ray's own surface interval "
                "(from its render with the usual samples, no gradient), plus --surface-context over the whole ray (0: coarse to fine)")
            .Value("surface-context", &o->surface_context, "samples over the whole ray beside --surface-samples")
            .Value("surface-margin", &o->surface_margin, "the intervals widened by this share of their width on each side")
            .Switch("surface-joint", &o->surface_joint,
                "with --surface-samples: train the coarse-to-fine pass too, the surface intervals from its fine pass (one loss)")
            .Value("pool-factor-max", &o->pool_factor_max,
                "sources among the k·V nearest views, k drawn from 2..this per step (wider baselines; 2: always the 2·V nearest)")
            .Value("spread", &o->spread,
                "share of the steps whose 2-3 sources are spread over the whole capture, as a user's photos are, instead of among "
                "the target's nearest (the sparse-input protocol's regime)")
            .Switch("lazy-images", &o->lazy_images,
                "decode each training image when a step uses it instead of holding all in memory (for large --scene sets)")
            .Value("log-every", &o->log_every, "steps per log row")
            .Value("checkpoint-every", &o->checkpoint_every, "steps per checkpoint")
            .Value("keep-every", &o->keep_every,
                "also keep the weights every this many steps as step_<step>.ckpt, without Adam's moments, to render or `average` "
                "(0: only latest.ckpt)")
            .Value("validate-every", &o->validate_every, "steps per validation")
            .Value("seed", &o->seed, "random seed")
            .Optional("init", &o->init_checkpoint, "a fresh run starts from these weights and their configuration (see `grow`)")
            .Switch("init-adam", &o->init_adam, "and from the Adam moments saved with them, where the --init file has them")
            .Switch("composite-background", &o->composite_background,
                "a fresh run (with --init too) renders what a ray leaves transparent in its scene's background colour (Blender scenes: "
                "white) instead of black, and its weights record it")
            .Add("world-size", po::value(&o->distributed.world_size)->default_value(1), "ranks of a data-parallel run (or WORLD_SIZE)")
            .Add("rank", po::value(&o->distributed.rank)->default_value(0), "this process's rank (or RANK)")
            .Value("master-addr", &o->distributed.master_addr, "rank 0's address (or MASTER_ADDR)")
            .Value("master-port", &o->distributed.master_port, "rank 0's TCP port (or MASTER_PORT)")
            .Value("dist-timeout", &o->distributed.timeout_s, "seconds a rank waits for the others before the run ends with an error");
        AddFeatureScale(d, &o->feature_scale);
        AddStepThreads(d, &o->step_threads);
        BindNetworkConfig(d, &o->network);
      },
      [](const TrainOptions& given) {
        TrainOptions o = given;
        o.distributed.FromEnvironment();  // the usual variables, where the flags were left at their defaults
        o.Check();
        const TrainSummary s = Train(o);
        if (s.last_step == s.first_step) {  // no step ran, so there is no PSNR to report
          std::cout << "train: no step trained; the run is at step " << s.last_step
                    << (s.last_step >= o.steps ? " (--steps)" : " (stopped)") << "\n";
          return;
        }
        std::cout << "train: steps " << s.first_step << " -> " << s.last_step << ", " << s.seconds << " s in total, last PSNR "
                  << s.last_psnr << " dB\n";
      });
}

constexpr char kSfmSummary[] =
    "Estimate poses and intrinsics of 2-3 photos with COLMAP (few-view settings, one shared camera, EXIF focal as "
    "the prior); where COLMAP's mapper places fewer than all photos, our few-view solver (essential matrix, PnP, Ceres "
    "bundle adjustment) works on its matches. Logs in <workspace>/colmap/logs/<step>.log.";
int SfmCommand(const std::vector<std::string>& args) {
  return RunCommand<SfmOptions>(
      "sfm", kSfmSummary, args,
      [](po::options_description& d, SfmOptions* o) {
        Flags(d)
            .Required("images", &o->images, "folder of photos")
            .Value("camera-model", &o->camera_model, "COLMAP camera model")
            .Value("focal-px", &o->focal_px, "focal prior in pixels (0: EXIF)")
            .Value("max-image-size", &o->max_image_size, "longest side of the photos as used")
            .Switch("refine-focal", &o->refine_focal, "let bundle adjustment refine focal and distortion")
            .Value("init-min-tri-angle", &o->init_min_tri_angle_deg, "degrees")
            .Value("init-min-num-inliers", &o->init_min_num_inliers, "initial pair inliers")
            .Value("max-num-features", &o->max_num_features, "SIFT features per photo")
            .Value("mapper", &o->mapper,
                "auto (COLMAP's mapper, then the few-view solver if it places fewer than all photos), colmap or own")
            .Switch("force", &o->force, "replace a workspace that holds another run");
        AddWorkspace(d, &o->workspace, "workspace folder (created if missing)");
      },
      [](const SfmOptions& o) {
        const SfmSummary s = RunSfm(o);
        std::printf("sfm: %s registered %d/%d photos, %d points, reprojection error %.3f px, mean track %.2f, focal %.1f px (%s), %.1f s\n",
                    s.mapper.c_str(), s.registered, s.images, s.points, s.mean_reprojection_error_px, s.mean_track_length, s.focal_px,
                    s.focal_source.c_str(), s.seconds);
      });
}

constexpr char kPrepareSummary[] =
    "Make a capture of many photos (8 or more, one camera) into an LLFF scene folder for eval-llff, import-llff or "
    "train --scene: COLMAP with its default settings (focal and distortion refined from 10 photos on), and where "
    "those build no acceptable model once more with denser features and a relaxed initial pair; undistortion to a "
    "pinhole camera, poses_bounds.npy with per-photo bounds from the points. A capture with too few photos registered "
    "or too large a reprojection error is refused, and nothing is written.";
int PrepareCommand(const std::vector<std::string>& args) {
  return RunCommand<PrepareOptions>(
      "prepare", kPrepareSummary, args,
      [](po::options_description& d, PrepareOptions* o) {
        Flags(d)
            .Required("images", &o->images, "folder of photos")
            .Required("out", &o->out, "scene folder to write")
            .Optional("report", &o->report, "also write the report (prepared or refused) to this JSON file")
            .Value("camera-model", &o->camera_model, "COLMAP camera model")
            .Value("focal-px", &o->focal_px, "focal prior in pixels (0: EXIF)")
            .Value("max-image-size", &o->max_image_size, "longest side of the photos as used")
            .Value("max-num-features", &o->max_num_features, "SIFT features per photo")
            .Value("min-registered", &o->min_registered, "refuse below this share of photos placed")
            .Value("max-reprojection-error", &o->max_reprojection_error_px, "refuse above this mean reprojection error (px)")
            .Value("settings", &o->settings,
                   "COLMAP settings: default, dense (denser features, relaxed initial pair), or auto: default, then dense where it is refused")
            .Switch("force", &o->force, "replace an existing scene folder")
            .Switch("keep-work", &o->keep_work, "keep a refused capture's COLMAP folder as <out>.refused/");
      },
      [](const PrepareOptions& o) {
        const PrepareSummary s = Prepare(o);
        std::printf("prepare: %s: registered %d/%d photos, %d points, reprojection error %.3f px, mean track %.2f, %.1f s (%s)\n",
                    o.images.c_str(), s.registered, s.photos, s.points, s.mean_reprojection_error_px, s.mean_track_length, s.seconds,
                    s.settings.c_str());
        if (!s.refused.empty()) throw Error(Msg() << o.images << ": refused: " << s.refused);
        std::printf("prepare: wrote %s (%s, %dx%d, focal %.1f px)\n", o.out.c_str(), s.kind.c_str(), s.width, s.height, s.focal_px);
      });
}

int RegisterCommand(const std::vector<std::string>& args) {
  return RunCommand<RegisterOptions>(
      "register",
      "Register further photos (e.g. held-out targets) into the fixed sfm model with COLMAP's image_registrator; the "
      "original cameras do not move. Run normalize afterwards.",
      args,
      [](po::options_description& d, RegisterOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace with an sfm model");
        Flags(d).Required("images", &o->images, "folder of further photos");
      },
      [](const RegisterOptions& o) {
        const std::vector<std::string> names = RegisterPhotos(o);
        std::cout << "register: " << names.size() << " photos registered as test views\n";
      });
}

int NormalizeCommand(const std::vector<std::string>& args) {
  return RunCommand<NormalizeOptions>(
      "normalize", "COLMAP model -> LLFF poses_bounds.npy and cameras.json, recentred and rescaled (normalization.json).", args,
      [](po::options_description& d, NormalizeOptions* o) { AddWorkspace(d, &o->workspace, "workspace with an sfm model"); },
      [](const NormalizeOptions& o) {
        const Scene scene = Normalize(o);
        std::cout << "normalize: " << scene.views.size() << " views (" << ToString(scene.kind) << ") in " << o.workspace << "/scene\n";
      });
}

int PoseErrorCommand(const std::vector<std::string>& args) {
  return RunCommand<PoseErrorOptions>(
      "pose-error",
      "Compare a workspace's cameras with reference poses (poses_bounds.npy): Umeyama similarity on the centres, then per "
      "view rotation error (deg), centre error (% of the reference extent) and focal error (%), as CSV on stdout.",
      args,
      [](po::options_description& d, PoseErrorOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace with scene/cameras.json");
        Flags(d)
            .Required("reference", &o->reference, "reference poses_bounds.npy")
            .Optional("names", &o->names, "file naming the reference rows, one per line (default: the images in "
                "images/ beside the reference, sorted)");
      },
      [](const PoseErrorOptions& o) { std::cout << PoseErrorCsv(o); });
}

constexpr char kSynthSummary[] =
    "Generate training scenes with exact cameras, forward-facing as LLFF, object-centric as Blender; deterministic given --seed.\n"
    "  --source procedural: one scene of textured spheres, boxes and planes under Lambert + ambient light, into --out.\n"
    "  --source furniture: --count scenes rendered from the Sweet Home 3D catalogues (Debian: sweethome3d-furniture) into\n"
    "    --out/object_NNNN (one model, views around it) or --out/forward_NNNN (models on a floor before a wall), with\n"
    "    --out/manifest.json naming every model and its licence; a rerun skips the scenes already written.";
int SynthCommand(const std::vector<std::string>& args) {
  return RunCommand<SynthOptions>(
      "synth", kSynthSummary, args,
      [](po::options_description& d, SynthOptions* o) {
        Flags(d)
            .Value("source", &o->source, "procedural | furniture")
            .Value("seed", &o->seed, "random seed")
            .Optional("kind", &o->kind,
                "forward | object | assembly (procedural: thin parts, cylinders, glossy paints, Blender format); default: forward for "
                "procedural, object for furniture")
            .Required("out", &o->out, "scene folder (procedural) or folder of scenes (furniture) to write")
            .Value("views", &o->views, "views (0: procedural 20 forward / 40 object; furniture 30 / 50)")
            .Value("width", &o->width, "image width (0: procedural 252 / 200; furniture 400 / 400)")
            .Value("height", &o->height, "image height (0: procedural 189 / 200; furniture 300 / 400)")
            .Value("baseline", &o->baseline, "procedural forward: camera spacing scale (1: LLFF-like)")
            .Switch("shadows", &o->shadows, "procedural: parts cast shadows from the light (off: the shading of earlier versions)")
            .Value("count", &o->count, "furniture: number of scenes")
            .Value("first", &o->first,
                "furniture: number of the first scene (scenes first .. first + count - 1, as a run from 0 numbers and draws them)")
            .Value("catalogues", &o->catalogues, "furniture: folder of .sh3f catalogues (or one file)")
            .Value("background", &o->background, "furniture object scenes: white (alpha kept) | random")
            .Value("jobs", &o->jobs, "furniture: scenes rendered at once (0: the core count)");
      },
      [](const SynthOptions& o) {
        if (o.source == "procedural") {
          std::cout << "wrote " << Synthesize(o) << " views to " << o.out << "\n";
          return;
        }
        const FurnitureReport r = SynthesizeFurniture(o.Furniture());
        std::cout << "synth: " << r.written << " scenes written, " << r.already_there << " already there, " << r.skipped << " skipped, in "
                  << std::fixed << std::setprecision(1) << r.seconds << " s; manifest: " << (std::filesystem::path(o.out) / "manifest.json").string()
                  << "\n";
      });
}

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
}

void PrintEval(const EvalSummary& s) {
  std::printf("eval: %d views, PSNR %.2f dB, SSIM %.3f, %.1f s per view (%.0f rays/s); wrote %s/metrics.json\n", s.views, s.psnr,
              s.ssim, s.seconds_per_view, s.rays_per_second, s.out.c_str());
}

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

int InferCommand(const std::vector<std::string>& args) {
  return RunCommand<InferOptions>(
      "infer",
      "Choose the weights for a workspace and compute each source view's feature map once (ws/model/features.ckpt) at the "
      "working resolution.",
      args,
      [](po::options_description& d, InferOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace with a scene (after normalize or import)");
        AddCheckpoint(d, &o->checkpoint);
        AddEncoding(d, &o->resolution, &o->resolution_given, &o->feature_scale, &o->feature_source);
      },
      [](const InferOptions& o) { Infer(o); });
}

int FinetuneCommand(const std::vector<std::string>& args) {
  return RunCommand<FinetuneOptions>(
      "finetune",
      "Fine-tune the infer stage's weights on the workspace's source views (each in turn the target of the others) into "
      "ws/model/finetune/; killed and rerun, it continues from its last checkpoint; rerun with more --steps to go on.",
      args,
      [](po::options_description& d, FinetuneOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace after infer");
        AddStepThreads(d, &o->step_threads);
        Flags(d)
            .Value("steps", &o->steps, "total steps (e.g. 1000, 10000, 30000)")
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

int RenderStageCommand(const std::vector<std::string>& args) {
  return RunCommand<RenderStageOptions>(
      "render",
      "Render the target views (held-out photos, or each source view from the others) as PNG stills with colour-mapped "
      "depth, and a camera path (spiral or orbit) as MP4 through ffmpeg or as a GIF, into ws/renders/.",
      args,
      [](po::options_description& d, RenderStageOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace after infer");
        AddRays(d, &o->render_scale, &o->mirror_average, &o->chunk_rays);
        Flags(d).Value("termination", &o->termination, "early ray termination threshold (0: off)");
        AddSamples(d, &o->coarse_samples, &o->fine_samples);
        AddSurfaceSampling(d, &o->surface_samples, &o->surface_context, &o->surface_scale);
        AddCameraPath(d, &o->path_frames, &o->path_size, &o->video, &o->path, &o->orbit_radius);
        Flags(d).Value("path-render-scale", &o->path_render_scale, "the camera path's rays at this fraction of the frame size, upsampled");
        Flags(d)
            .Optional("cameras", &o->cameras,
                "render these cameras instead (transforms.json, nerfstudio camera_path.json or cameras.json; poses in the frame "
                "`export --format transforms` writes) into renders/<name>/")
            .Optional("name", &o->cameras_name, "folder name for --cameras (default: the file's stem)")
            .Value("depth-format", &o->depth_format, "depth as data beside each preview: none, png16, npy or pfm")
            .Value("depth-units", &o->depth_units,
                "workspace (its units) or photos (the sfm model's units, or an imported scene's own: scene/normalization.json)")
            .Switch("point-cloud", &o->point_cloud, "also a coloured point cloud <view>.ply from each render's depth");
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
        Flags(d)
            .Optional("lpips", &o->lpips, "TorchScript LPIPS module: forward(a, b) on [1,3,H,W] in [-1,1]")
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
            .Optional("holdout", &o->holdout, "folder of further photos to register and evaluate against")
            .Value("finetune", &o->finetune, "fine-tuning steps (0: none)")
            .Value("focal-px", &o->focal_px, "sfm's focal prior in pixels (0: EXIF)")
            .Optional("from", &o->from, "rerun from this stage on")
            .Optional("only", &o->only, "run only this stage")
            .Switch("force", &o->force, "rerun every stage (and replace another run's photos)")
            .Switch("json", &o->json, "print metrics.json to stdout at the end (the stages' lines go to stderr)");
        AddCheckpoint(d, &o->checkpoint);
        AddEncoding(d, &o->resolution, &o->resolution_given, &o->feature_scale, &o->feature_source);
        AddRays(d, &o->render_scale, &o->mirror_average, nullptr);
        AddCameraPath(d, &o->path_frames, &o->path_size, &o->video, &o->path, &o->orbit_radius);
        Flags(d).Value("path-render-scale", &o->path_render_scale, "the camera path's rays at this fraction of the frame size, upsampled");
      },
      [](const RunOptions& o) {
        JsonOutput json(o.json);
        RunPipeline(o);
        json.Print(metrics_layout::Json(Workspace(o.workspace).MetricsDir()));
      });
}

std::string BenchSummary() {
  return "Speed against error: the evaluation protocol's first --views test views under the baseline (the checkpoint's "
         "samples, exact savings on, approximations off) and under each --sweep / --config, in one process. Writes "
         "bench.csv (with speed-up and PSNR change against the baseline, and the matmul GFLOP/s measured before each "
         "configuration, with its seconds scaled to a 100 GFLOP/s machine), bench.png and profile.csv. Keys:" +
         BenchKeysHelp();
}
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
      [](const BenchOptions& o) { std::cout << "bench: wrote " << Bench(o) << "/bench.csv\n"; });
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

constexpr char kGrowSummary[] =
    "Write a larger network that computes exactly what --checkpoint computes: wider density or colour MLPs, more "
    "view-fusion layers, a wider feature-net encoder, the sources' pixel colours as inputs, a code of each sample's "
    "position on its ray for the ray attention. New units start with zero outgoing weights, new inputs with zero "
    "weights and new layers as the identity; train it further with `train --init OUT`. "
    "Only the weights are kept (no optimizer state, step 0).";
int GrowCommand(const std::vector<std::string>& args) {
  return RunCommand<GrowOptions>(
      "grow", kGrowSummary, args,
      [](po::options_description& d, GrowOptions* o) {
        Flags(d)
            .Required("checkpoint", &o->checkpoint, "trained weights")
            .Required("out", &o->out, "the grown checkpoint file")
            .Value("density-hidden", &o->growth.density_hidden, "density MLP width (0: keep)")
            .Value("fusion-layers", &o->growth.fusion_layers, "view-fusion layers (0: keep)")
            .Value("enc-channels-1", &o->growth.enc_channels_1, "feature-net channels at H/2 (0: keep)")
            .Value("enc-channels-2", &o->growth.enc_channels_2, "feature-net channels at H/4 (0: keep)")
            .Value("enc-channels-3", &o->growth.enc_channels_3, "feature-net channels at H/8 (0: keep)")
            .Value("ray-position-frequencies", &o->growth.ray_position_frequencies,
                "the ray attention also reads each sample's position on its ray, coded at this many frequencies (zero weights; 0: keep)");
        // Flags spell "color" as the network's fields and modules do (color_hidden, color_mlp); the
        // "colour" spellings they had before stay as aliases.
        AddIntWithAlias(d, "color-hidden", "colour-hidden", &o->growth.color_hidden, "colour MLP width (0: keep)");
        AddSwitchWithAlias(d, "pixel-colors", "pixel-colours", &o->growth.pixel_colours,
                           "the view tokens and the colour head also read the sources' pixel colours, their mean and spread (zero weights)");
      },
      [](const GrowOptions& o) { std::cout << "grow: wrote " << o.out << " (" << ConfigToJson(GrowFile(o).config).dump() << ")\n"; });
}

constexpr char kAverageSummary[] =
    "Write the mean of the weights of two or more checkpoints of the same network (branches trained on from the same weights, or one "
    "run's later checkpoints): one network that renders at the cost of one. Only the weights are kept (no optimizer state, step 0); "
    "train on from it with `train --init OUT`.";
int AverageCommand(const std::vector<std::string>& args) {
  return RunCommand<AverageOptions>(
      "average", kAverageSummary, args,
      [](po::options_description& d, AverageOptions* o) {
        Flags(d)
            .RequiredMany("checkpoint", &o->checkpoints, "the checkpoints to average")
            .Many("weights", &o->weights, "one weight per checkpoint (default: equal)")
            .Required("out", &o->out, "the averaged checkpoint file");
      },
      [](const AverageOptions& o) {
        const Checkpoint mean = AverageFiles(o);
        if (mean.meta.contains("config_kept_from_first"))
          for (const auto& [field, value] : mean.meta["config_kept_from_first"].items())
            std::cerr << "notice: the checkpoints differ in '" << field << "'; the average keeps " << o.checkpoints[0] << "'s "
                      << value.dump() << "\n";
        std::cout << "average: wrote " << o.out << " (the mean of " << o.checkpoints.size() << " checkpoints)\n";
      });
}

int VersionCommand(const std::vector<std::string>&) {
  std::cout << "sparsenvs " << kVersion << "\n"
            << "blas: " << DescribeBlas(BoundBlas()) << "\n";
  return 0;
}

int HelpCommand(const std::vector<std::string>& args);

const std::vector<Command> kCommands = {
    {"help", "list the commands, or `help COMMAND` for one command's options", HelpCommand},
    {"version", "print the version", VersionCommand},
    {"sfm", "poses and intrinsics of 2-3 photos with COLMAP", SfmCommand},
    {"register", "register further photos into the fixed sfm model", RegisterCommand},
    {"prepare", "a capture of many photos to an LLFF scene (evaluation or training data)", PrepareCommand},
    {"normalize", "COLMAP model to LLFF conventions, recentred and rescaled", NormalizeCommand},
    {"infer", "choose the weights and compute the source feature maps", InferCommand},
    {"finetune", "fine-tune the weights on the scene's own views (resumable)", FinetuneCommand},
    {"render", "render target views and a camera-path video", RenderStageCommand},
    {"eval", "PSNR/SSIM of the renders, metrics.json and report.html", EvalStageCommand},
    {"run", "photos to novel views and metrics: every stage in order", RunPipelineCommand},
    {"pose-error", "pose accuracy against reference poses (Umeyama-aligned)", PoseErrorCommand},
    {"import-llff", "import an LLFF scene (poses_bounds.npy + images)", ImportLlffCommand},
    {"import-blender", "import a Blender NeRF-synthetic scene (transforms_*.json)", ImportBlenderCommand},
    {"import-transforms", "import an instant-ngp / nerfstudio transforms.json", ImportTransformsCommand},
    {"export", "export cameras as COLMAP (txt/bin), LLFF or transforms.json", ExportCommand},
    {"downscale", "downscale photos, EXIF kept and adjusted", DownscaleCommand},
    {"synth", "generate a procedural scene with exact cameras", SynthCommand},
    {"train", "train the generalizable model (resumable)", TrainCommand},
    {"eval-llff", "evaluate on an LLFF scene (the evaluation protocol)", EvalLlffCommand},
    {"eval-blender", "evaluate on a Blender scene (the evaluation protocol)", EvalBlenderCommand},
    {"bench", "speed against error: sweep render settings on an evaluation scene", BenchCommand},
    {"model-info", "parameters per module and FLOPs per ray of the default weights or a checkpoint", ModelInfoCommand},
    {"grow", "a larger network that computes what a checkpoint computes", GrowCommand},
    {"average", "the mean of the weights of checkpoints of one network", AverageCommand},
};

int HelpCommand(const std::vector<std::string>& args) {
  if (!args.empty() && args[0] != "--help" && args[0] != "-h") {
    for (const Command& c : kCommands)
      if (args[0] == c.name) return c.run({"--help"});
    std::cerr << "sparsenvs help: unknown command '" << args[0] << "'\n";
    return kUsageError;
  }
  std::cout << "sparsenvs " << kVersion << ": novel views from 2-3 photos.\n\nUsage: sparsenvs <command> [options]\n\nCommands:\n";
  for (const Command& c : kCommands) std::printf("  %-18s %s\n", c.name, c.brief);
  std::cout << "\nRun `sparsenvs <command> --help` for a command's options.\n";
  return 0;
}

}  // namespace

const std::vector<Command>& Commands() { return kCommands; }

}  // namespace sparsenvs
