#include "pipeline/cli/commands.h"

#include <cstdio>
#include <iostream>
#include <sstream>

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
    {"help", "list the commands, or `help COMMAND` for one command's options (`help --man`: this manual as a man page)", "", HelpCommand},
    {"version", "print the version", "", VersionCommand},
    {"sfm", "poses and intrinsics of 2-3 photos with COLMAP", "sparsenvs sfm --images photos --workspace ws/mine", SfmCommand},
    {"register", "register further photos into the fixed sfm model", "sparsenvs register --workspace ws/mine --images held_out", RegisterCommand},
    {"prepare", "a capture of many photos to an LLFF scene (evaluation or training data)", "sparsenvs prepare --images capture --out scenes/capture", PrepareCommand},
    {"normalize", "COLMAP model to LLFF conventions, recentred and rescaled", "sparsenvs normalize --workspace ws/mine", NormalizeCommand},
    {"infer", "choose the weights and compute the source feature maps", "sparsenvs infer --workspace ws/mine", InferCommand},
    {"finetune", "fine-tune the weights, or fit splats, on the scene's own views (resumable)", "sparsenvs finetune --workspace ws/mine --steps 1000", FinetuneCommand},
    {"render", "render target views and a camera-path video", "sparsenvs render --workspace ws/mine --depth-format npy", RenderStageCommand},
    {"eval", "PSNR/SSIM of the renders, metrics.json and report.html", "sparsenvs eval --workspace ws/mine", EvalStageCommand},
    {"run", "photos to novel views and metrics: every stage in order", "sparsenvs run --images examples/fern3/images --holdout examples/fern3/holdout/images --workspace ws/fern3", RunPipelineCommand},
    {"pose-error", "pose accuracy against reference poses (Umeyama-aligned)", "sparsenvs pose-error --workspace ws/mine --reference scenes/capture/poses_bounds.npy", PoseErrorCommand},
    {"import-llff", "import an LLFF scene (poses_bounds.npy + images)", "sparsenvs import-llff --scene scenes/fern --workspace ws/fern", ImportLlffCommand},
    {"import-blender", "import a Blender NeRF-synthetic scene (transforms_*.json)", "sparsenvs import-blender --scene scenes/lego --workspace ws/lego", ImportBlenderCommand},
    {"import-transforms", "import an instant-ngp / nerfstudio transforms.json", "sparsenvs import-transforms --file capture/transforms.json --workspace ws/capture", ImportTransformsCommand},
    {"export", "export cameras as COLMAP (txt/bin), LLFF or transforms.json", "sparsenvs export --workspace ws/mine --format colmap-txt", ExportCommand},
    {"downscale", "downscale photos, EXIF kept and adjusted", "sparsenvs downscale --images photos --out photos_small --max-size 1008", DownscaleCommand},
    {"synth", "generate a procedural scene with exact cameras", "sparsenvs synth --seed 0 --kind object --out scenes/synth_object_000", SynthCommand},
    {"train", "train the generalizable model (resumable)", "sparsenvs train --data scenes/train --out runs/mine --steps 6000", TrainCommand},
    {"eval-llff", "evaluate on an LLFF scene (the evaluation protocol)", "sparsenvs eval-llff --scene scenes/fern --protocol sparse3", EvalLlffCommand},
    {"eval-blender", "evaluate on a Blender scene (the evaluation protocol)", "sparsenvs eval-blender --scene scenes/lego --protocol sparse3", EvalBlenderCommand},
    {"bench", "speed against error: sweep render settings on an evaluation scene", "sparsenvs bench --scene scenes/fern --sweep fixed=0,1", BenchCommand},
    {"bench-splats", "the splat rasteriser's frames per second on a workspace's splats", "sparsenvs bench-splats --workspace ws/mine", BenchSplatsCommand},
    {"model-info", "parameters per module and FLOPs per ray of the default weights or a checkpoint", "sparsenvs model-info --checkpoint runs/mine/latest.ckpt", ModelInfoCommand},
    {"grow", "a larger network that computes what a checkpoint computes", "sparsenvs grow --checkpoint runs/mine/latest.ckpt --out runs/wider.ckpt --density-hidden 128", GrowCommand},
    {"average", "the mean of the weights of checkpoints of one network", "sparsenvs average --checkpoint runs/a/latest.ckpt runs/b/latest.ckpt --out runs/mean.ckpt", AverageCommand},
};

// Text for roff: backslashes and hyphen-minus escaped (options copy as typed), and a line that
// would start with a control character ('.' or '\'') guarded.
std::string Roff(const std::string& text) {
  std::string out;
  bool line_start = true;
  for (char c : text) {
    if (line_start && (c == '.' || c == '\'')) out += "\\&";
    if (c == '\\') out += "\\e";
    else if (c == '-') out += "\\-";
    else out += c;
    line_start = c == '\n';
  }
  return out;
}

// The manual page (`help --man`, installed as man1/sparsenvs.1.gz): each command's --help, its
// summary as a filled paragraph, its usage, example and options as they print.
int ManPage() {
  std::ostringstream page;
  page << ".TH SPARSENVS 1 \"\" \"sparsenvs " << kVersion << "\" \"User Commands\"\n"
       << ".SH NAME\nsparsenvs \\- novel views of a scene from 2 or 3 photos\n"
       << ".SH SYNOPSIS\n.B sparsenvs\n.I command\n[\\fIoptions\\fR]\n"
       << ".SH DESCRIPTION\n"
       << Roff("A staged pipeline in one workspace folder: sfm (COLMAP, poses and intrinsics of the photos), normalize (LLFF "
               "conventions), infer (a generalizable neural renderer, no per-scene training), finetune (optional: the network or a "
               "set of 3D Gaussians fitted to the photos), render (stills, depth, a camera-path video) and eval (PSNR, SSIM, "
               "metrics.json, an HTML report). Each stage reruns on its own when its inputs change; run chains them.")
       << "\n.SH COMMANDS\n";
  for (const Command& c : kCommands) {
    if (std::string(c.name) == "help" || std::string(c.name) == "version") {
      page << ".SS " << c.name << "\n" << Roff(c.brief) << ".\n";
      continue;
    }
    std::ostringstream help;
    std::streambuf* previous = std::cout.rdbuf(help.rdbuf());
    const int status = c.run({"--help"});
    std::cout.rdbuf(previous);
    if (status != 0) throw Error(Msg() << "help --man: " << c.name << " --help failed");
    // Usage, summary, example, options: the blocks between blank lines.
    std::vector<std::string> blocks;
    const std::string text = help.str();
    for (size_t at = 0; at < text.size();) {
      const size_t end = text.find("\n\n", at);
      blocks.push_back(text.substr(at, end == std::string::npos ? std::string::npos : end - at));
      if (end == std::string::npos) break;
      at = end + 2;
    }
    page << ".SS " << c.name << "\n" << Roff(c.brief) << ".\n";
    for (size_t i = 0; i < blocks.size(); ++i) {
      if (blocks[i].find_first_not_of("\n ") == std::string::npos) continue;
      if (i == 1) page << ".PP\n" << Roff(blocks[i]) << "\n";
      else page << ".PP\n.nf\n" << Roff(blocks[i]) << "\n.fi\n";
    }
  }
  page << ".SH EXIT STATUS\n0: done. 1: an error, one line on standard error naming the file and the problem; the workspace keeps "
          "what it had. 2: a usage error.\n"
       << ".SH FILES\n.TP\n.I share/sparsenvs/weights/\n"
       << Roff("the default weights, beside the installed binary (bin/sparsenvs finds ../share/sparsenvs/weights)") << "\n"
       << ".TP\n.I share/sparsenvs/examples/fern3/\n" << Roff("three example photos and a held-out one") << "\n"
       << ".SH SEE ALSO\n.BR colmap (1),\n.BR ffmpeg (1)\n";
  std::cout << page.str();
  return 0;
}

int HelpCommand(const std::vector<std::string>& args) {
  if (!args.empty() && args[0] == "--man") return ManPage();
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

const char* CommandExample(const std::string& name) {
  for (const Command& c : kCommands)
    if (name == c.name) return c.example;
  return "";
}

}  // namespace sparsenvs
