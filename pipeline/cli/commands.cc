#include "pipeline/cli/commands.h"

#include <boost/program_options.hpp>
#include <iostream>

#include "io/check.h"
#include "pipeline/export.h"
#include "pipeline/import.h"
#include "pipeline/photos.h"
#include "sparsenvs/version.h"

namespace sparsenvs {
namespace po = boost::program_options;
namespace {

constexpr int kUsageError = 2;

// Parses `args` into `options` through `bind`, handles --help, runs options.Check(), then `run`.
// User errors become one line on stderr and exit status 1; bad usage exits with 2.
template <typename Options, typename Bind, typename Run>
int RunCommand(const char* name, const char* summary, const std::vector<std::string>& args, Bind bind, Run run) {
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

// ---- one entry per command: its flags (bound to the options struct) and what it does.

constexpr char kImportLlffSummary[] =
    "Import an LLFF scene (poses_bounds.npy + images_<factor>/) into a workspace: its images, cameras.json, "
    "poses_bounds.npy, views.json (test = every 8th view).";
int ImportLlffCommand(const std::vector<std::string>& args) {
  return RunCommand<ImportLlffOptions>(
      "import-llff", kImportLlffSummary, args,
      [](po::options_description& d, ImportLlffOptions* o) {
        d.add_options()("scene", po::value(&o->scene)->required(), "LLFF scene folder")(
            "workspace", po::value(&o->workspace)->required(), "workspace folder (created if missing)")(
            "factor", po::value(&o->factor)->default_value(o->factor), "read images_<factor>/ (1: images/)");
      },
      [](const ImportLlffOptions& o) {
        const Scene scene = ImportLlff(o);
        std::cout << "imported " << scene.views.size() << " views (" << ToString(scene.kind) << ") into " << o.workspace << "\n";
      });
}

constexpr char kImportBlenderSummary[] =
    "Import a Blender NeRF-synthetic scene (transforms_{train,val,test}.json): RGBA composited on white, "
    "area-downsampled to --resolution, near 2 / far 6.";
int ImportBlenderCommand(const std::vector<std::string>& args) {
  return RunCommand<ImportBlenderOptions>(
      "import-blender", kImportBlenderSummary, args,
      [](po::options_description& d, ImportBlenderOptions* o) {
        d.add_options()("scene", po::value(&o->scene)->required(), "Blender scene folder")(
            "workspace", po::value(&o->workspace)->required(), "workspace folder (created if missing)")(
            "resolution", po::value(&o->resolution)->default_value(o->resolution), "output image width in pixels");
      },
      [](const ImportBlenderOptions& o) {
        const Scene scene = ImportBlender(o);
        std::cout << "imported " << scene.views.size() << " views (" << ToString(scene.kind) << ") into " << o.workspace << "\n";
      });
}

constexpr char kImportTransformsSummary[] =
    "Import an instant-ngp transforms.json. The format has no depth bounds: they are derived from the camera "
    "geometry unless --near/--far are given.";
int ImportTransformsCommand(const std::vector<std::string>& args) {
  return RunCommand<ImportTransformsOptions>(
      "import-transforms", kImportTransformsSummary, args,
      [](po::options_description& d, ImportTransformsOptions* o) {
        d.add_options()("file", po::value(&o->file)->required(), "transforms.json")(
            "workspace", po::value(&o->workspace)->required(), "workspace folder (created if missing)")(
            "near", po::value(&o->near)->default_value(o->near), "near bound (0: derived)")(
            "far", po::value(&o->far)->default_value(o->far), "far bound (0: derived)");
      },
      [](const ImportTransformsOptions& o) {
        const Scene scene = ImportTransforms(o);
        std::cout << "imported " << scene.views.size() << " views (" << ToString(scene.kind) << ") into " << o.workspace << "\n";
      });
}

constexpr char kExportSummary[] =
    "Export the workspace's cameras for other tools: colmap-txt / colmap-bin (COLMAP GUI, model_analyzer), "
    "llff (poses_bounds.npy + images_<k>/), transforms (instant-ngp, nerfstudio).";
int ExportCommand(const std::vector<std::string>& args) {
  return RunCommand<ExportOptions>(
      "export", kExportSummary, args,
      [](po::options_description& d, ExportOptions* o) {
        d.add_options()("workspace", po::value(&o->workspace)->required(), "workspace folder")(
            "format", po::value(&o->format)->required(), "colmap-txt | colmap-bin | llff | transforms")(
            "out", po::value(&o->out), "output folder (default: <workspace>/export/<format>)");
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
        d.add_options()("images", po::value(&o->images)->required(), "folder of photos")(
            "out", po::value(&o->out)->required(), "output folder")(
            "max-size", po::value(&o->max_size)->default_value(o->max_size), "longest side in pixels")(
            "jpeg-quality", po::value(&o->jpeg_quality)->default_value(o->jpeg_quality), "JPEG quality 1..100");
      },
      [](const DownscaleOptions& o) { std::cout << "wrote " << DownscalePhotos(o).size() << " photos to " << o.out << "\n"; });
}

int VersionCommand(const std::vector<std::string>&) {
  std::cout << "sparsenvs " << kVersion << "\n";
  return 0;
}

int HelpCommand(const std::vector<std::string>& args);

const std::vector<Command> kCommands = {
    {"help", "list the commands, or `help COMMAND` for one command's options", HelpCommand},
    {"version", "print the version", VersionCommand},
    {"import-llff", "import an LLFF scene (poses_bounds.npy + images)", ImportLlffCommand},
    {"import-blender", "import a Blender NeRF-synthetic scene (transforms_*.json)", ImportBlenderCommand},
    {"import-transforms", "import an instant-ngp / nerfstudio transforms.json", ImportTransformsCommand},
    {"export", "export cameras as COLMAP (txt/bin), LLFF or transforms.json", ExportCommand},
    {"downscale", "downscale photos, EXIF kept and adjusted", DownscaleCommand},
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
