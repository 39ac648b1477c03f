// The commands that make weights and training data: train, synth, grow, average.
#include <boost/program_options.hpp>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <string>
#include <vector>

#include "io/check.h"
#include "model/network_config.h"
#include "pipeline/cli/commands.h"
#include "pipeline/cli/option_groups.h"
#include "pipeline/cli/run_command.h"
#include "pipeline/datagen/synth.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/train/average.h"
#include "pipeline/train/grow.h"
#include "pipeline/train/train.h"

namespace sparsenvs::cli {

namespace {

// --net.<field> for every NetworkConfig field.
void BindNetworkConfig(po::options_description& d, NetworkConfig* config) {
  ForEachConfigField(*config, [&](const char* name, auto& value) {
    Flags(d).Value((std::string("net.") + name).c_str(), &value, "network config (fresh runs only)");
  });
}

}  // namespace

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
            .Switch("shadows", &o->shadows, "procedural: parts cast hard shadows from the light (off: lit without shadows)")
            .Value("count", &o->count, "furniture: number of scenes")
            .Value("first", &o->first,
                "furniture: number of the first scene (scenes first .. first + count - 1, as a run from 0 numbers and draws them)")
            .Value("catalogues", &o->catalogues, "furniture: folder of .sh3f catalogues (or one file)")
            .Value("background", &o->background, "furniture object scenes: white (alpha kept) | random")
            .Value("jobs", &o->jobs, "furniture: scenes rendered at once (0: the core count)");
      },
      [](const SynthOptions& o) {
        if (o.source == "procedural") {
          const auto views = Synthesize(o);  // before "wrote": a failed synth prints nothing on stdout
          std::cout << "wrote " << views << " views to " << o.out << "\n";
          return;
        }
        const FurnitureReport r = SynthesizeFurniture(o.Furniture());
        std::cout << "synth: " << r.written << " scenes written, " << r.already_there << " already there, " << r.skipped << " skipped, in "
                  << std::fixed << std::setprecision(1) << r.seconds << " s; manifest: " << (std::filesystem::path(o.out) / "manifest.json").string()
                  << "\n";
      });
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
        // Flags spell "color" as the network's fields and modules do (color_hidden, color_mlp), and
        // take the "colour" spellings as aliases.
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

}  // namespace sparsenvs::cli
