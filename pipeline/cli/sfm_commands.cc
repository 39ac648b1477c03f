// The commands that estimate, import, export and prepare cameras: sfm, register, prepare,
// normalize, pose-error, import-llff / import-blender / import-transforms, export, downscale.
#include <boost/program_options.hpp>
#include <iomanip>
#include <iostream>
#include <string>
#include <vector>

#include "io/check.h"
#include "pipeline/cli/commands.h"
#include "pipeline/cli/option_groups.h"
#include "pipeline/cli/run_command.h"
#include "pipeline/common/photos.h"
#include "pipeline/sfm/export.h"
#include "pipeline/sfm/import.h"
#include "pipeline/sfm/normalize.h"
#include "pipeline/sfm/pose_error.h"
#include "pipeline/sfm/prepare.h"
#include "pipeline/sfm/register.h"
#include "pipeline/sfm/sfm.h"
#include "pipeline/stages/splat_ply.h"

namespace sparsenvs::cli {

// ---- one entry per command: its flags (bound to the options struct) and what it does.

namespace {

void PrintImported(const Scene& scene, const std::string& workspace) {
  std::cout << "imported " << scene.views.size() << " views (" << ToString(scene.kind) << ") into " << workspace << "\n";
}

}  // namespace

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
    "Import an instant-ngp / nerfstudio transforms.json. The format has no depth bounds: they are derived from the camera "
    "geometry unless --near/--far are given. Fisheye photos (camera_model OPENCV_FISHEYE, or is_fisheye; OpenCV's fisheye "
    "model, k1..k4) are undistorted to pinhole PNGs of the same focal and centre, cutting what lies beyond that view.";
int ImportTransformsCommand(const std::vector<std::string>& args) {
  return RunCommand<ImportTransformsOptions>(
      "import-transforms", kImportTransformsSummary, args,
      [](po::options_description& d, ImportTransformsOptions* o) {
        Flags(d)
            .Required("file", &o->file, "transforms.json")
            .Value("near", &o->near, "near bound (0: derived)")
            .Value("far", &o->far, "far bound (0: derived)")
            .Switch("require-images", &o->require_images,
                "refuse a file that lists a frame whose image is missing (default: such frames are skipped, with a count, as "
                "instant-ngp skips them)");
        AddWorkspace(d, &o->workspace, "workspace folder (created if missing)");
      },
      [](const ImportTransformsOptions& o) { PrintImported(ImportTransforms(o), o.workspace); });
}

constexpr char kExportSummary[] =
    "Export the workspace's cameras for other tools: colmap-txt / colmap-bin (images/ and sparse/0/ with the sfm model's points "
    "and keypoints, in the workspace's frame: COLMAP's own steps, Gaussian-splatting trainers), llff (poses_bounds.npy + images/, "
    "or images_<k>/ for an imported scene's k-times smaller images), transforms (instant-ngp, nerfstudio: transforms.json with images/, the "
    "splits and the points as sparse_pc.ply, the world turned so that the cameras' up is +z, recorded as applied_transform); and 3dgs-ply, the splats of "
    "`finetune --method splats` as a 3D Gaussian splatting PLY (point_cloud.ply) for splat viewers.";
int ExportCommand(const std::vector<std::string>& args) {
  return RunCommand<ExportOptions>(
      "export", kExportSummary, args,
      [](po::options_description& d, ExportOptions* o) {
        AddWorkspace(d, &o->workspace, "workspace folder");
        Flags(d)
            .Required("format", &o->format, "colmap-txt | colmap-bin | llff | transforms | 3dgs-ply")
            .Optional("out", &o->out, "output folder (default: <workspace>/export/<format>)");
      },
      [](const ExportOptions& o) {
        const std::string written = o.format == "3dgs-ply" ? ExportSplats(o.workspace, o.out) : Export(o);  // before "wrote": a failed export prints nothing
        std::cout << "wrote " << written << "\n";
      });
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
      [](const DownscaleOptions& o) {
        const size_t photos = DownscalePhotos(o).size();  // before "wrote": a failed downscale prints nothing on stdout
        std::cout << "wrote " << photos << " photos to " << o.out << "\n";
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
            .Optional("images", &o->images, "folder of photos")
            .Optional("input-video", &o->input_video,
                "a video instead: its sharpest frame in each of --video-frames equal spans of time, into <workspace>/input_frames/")
            .Value("video-frames", &o->video_frames, "how many frames of --input-video");
        AddSfmGroup(d, o);
        Flags(d).Switch("force", &o->force, "replace a workspace that holds another run");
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
            .Optional("report", &o->report, "also write the report (prepared or refused) to this JSON file");
        AddColmapPhotos(d, &o->camera_model, &o->focal_px, &o->max_image_size, &o->max_num_features);
        Flags(d)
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

}  // namespace sparsenvs::cli
