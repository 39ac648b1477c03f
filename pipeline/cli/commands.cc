#include "pipeline/cli/commands.h"

#include <cstdio>
#include <iostream>

#include "model/blas.h"
#include "pipeline/cli/run_command.h"
#include "sparsenvs/version.h"

namespace sparsenvs {
namespace {

using namespace cli;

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

// One line per command, in the table's order; every command of the table has one (CliTest).
const std::pair<const char*, const char*> kExamples[] = {
    {"sfm", "sparsenvs sfm --images photos --workspace ws/mine"},
    {"register", "sparsenvs register --workspace ws/mine --images held_out"},
    {"prepare", "sparsenvs prepare --images capture --out scenes/capture"},
    {"normalize", "sparsenvs normalize --workspace ws/mine"},
    {"infer", "sparsenvs infer --workspace ws/mine"},
    {"finetune", "sparsenvs finetune --workspace ws/mine --steps 1000"},
    {"render", "sparsenvs render --workspace ws/mine --depth-format npy"},
    {"eval", "sparsenvs eval --workspace ws/mine"},
    {"run", "sparsenvs run --images examples/fern3/images --holdout examples/fern3/holdout/images --workspace ws/fern3"},
    {"pose-error", "sparsenvs pose-error --workspace ws/mine --reference scenes/capture/poses_bounds.npy"},
    {"import-llff", "sparsenvs import-llff --scene scenes/fern --workspace ws/fern"},
    {"import-blender", "sparsenvs import-blender --scene scenes/lego --workspace ws/lego"},
    {"import-transforms", "sparsenvs import-transforms --file capture/transforms.json --workspace ws/capture"},
    {"export", "sparsenvs export --workspace ws/mine --format colmap-txt"},
    {"downscale", "sparsenvs downscale --images photos --out photos_small --max-size 1008"},
    {"synth", "sparsenvs synth --seed 0 --kind object --out scenes/synth_object_000"},
    {"train", "sparsenvs train --data scenes/train --out runs/mine --steps 6000"},
    {"eval-llff", "sparsenvs eval-llff --scene scenes/fern --protocol sparse3"},
    {"eval-blender", "sparsenvs eval-blender --scene scenes/lego --protocol sparse3"},
    {"bench", "sparsenvs bench --scene scenes/fern --sweep fixed=0,1"},
    {"model-info", "sparsenvs model-info --checkpoint runs/mine/latest.ckpt"},
    {"grow", "sparsenvs grow --checkpoint runs/mine/latest.ckpt --out runs/wider.ckpt --density-hidden 128"},
    {"average", "sparsenvs average --checkpoint runs/a/latest.ckpt runs/b/latest.ckpt --out runs/mean.ckpt"},
};

}  // namespace

const std::vector<Command>& Commands() { return kCommands; }

const char* CommandExample(const std::string& name) {
  for (const auto& [command, example] : kExamples)
    if (name == command) return example;
  return "";
}

}  // namespace sparsenvs
