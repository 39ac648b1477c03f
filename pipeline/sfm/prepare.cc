#include "pipeline/sfm/prepare.h"

#include <algorithm>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "io/exif.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "pipeline/common/colmap_runner.h"
#include "pipeline/common/photos.h"
#include "pipeline/common/stage.h"
#include "pipeline/sfm/normalize.h"
#include "pipeline/sfm/sfm.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

void PrepareOptions::Check() const {
  if (images.empty()) throw Error("missing --images");
  if (out.empty()) throw Error("missing --out");
  CheckColmapPhotoOptions(camera_model, focal_px, max_image_size, max_num_features);
  if (min_photos < 3) throw Error("--min-photos must be at least 3");
  if (!(min_registered > 0 && min_registered <= 1)) throw Error("--min-registered must be in (0, 1]");
  if (!(max_reprojection_error_px > 0)) throw Error("--max-reprojection-error must be positive");
}

std::string PrepareSummary::Json() const {
  return json{{"format", "sparsenvs-prepare"}, {"version", 1}, {"images", images}, {"out", out},
              {"status", refused.empty() ? "prepared" : "refused"}, {"refused", refused}, {"photos", photos},
              {"registered", registered}, {"unregistered", unregistered}, {"points", points},
              {"mean_reprojection_error_px", mean_reprojection_error_px}, {"mean_track_length", mean_track_length},
              {"focal_px", focal_px}, {"focal_source", focal_source}, {"width", width}, {"height", height}, {"kind", kind},
              {"seconds", seconds}}
             .dump(1) + "\n";
}

namespace {

// The photos, once each decodes and all share one size (one camera per folder); throws naming the
// first photo that does not.
std::vector<fs::path> CheckPhotos(const PrepareOptions& o) {
  const std::vector<fs::path> photos = ListImages(o.images);
  if (static_cast<int>(photos.size()) < o.min_photos)
    throw Error(Msg() << o.images << ": holds " << photos.size() << " photos; prepare reconstructs captures of at least " << o.min_photos
                      << " (for 2-3 photos use `sparsenvs run` or `sparsenvs sfm`)");
  const cv::Size first = ReadImageSize(photos.front());
  for (const fs::path& p : photos) {
    const cv::Size s = ReadImageSize(p);
    if (s != first)
      throw Error(Msg() << p.string() << ": is " << s.width << "x" << s.height << " but " << photos.front().string() << " is " << first.width
                        << "x" << first.height << "; prepare gives one folder one camera, so its photos must share one size");
  }
  return photos;
}

// Removes the staged folder unless it was moved into place.
struct StagedFolder {
  fs::path path;
  ~StagedFolder() {
    std::error_code ignored;
    if (!path.empty()) fs::remove_all(path, ignored);
  }
};

// The reason COLMAP's mapper gives in its log for building no model, for the refusal line.
std::string MapperReason(const fs::path& log) {
  std::string text;
  try {
    text = ReadFile(log);
  } catch (const Error&) {
    return "";
  }
  if (text.find("No good initial image pair found") != std::string::npos) return "no initial image pair with enough matches";
  return "";
}

void Summarize(const ColmapModel& model, const std::vector<fs::path>& photos, PrepareSummary* s) {
  const ModelStatistics statistics = SummarizeModel(model);
  s->registered = statistics.registered;
  s->points = statistics.points;
  s->mean_reprojection_error_px = statistics.mean_reprojection_error_px;
  s->mean_track_length = statistics.mean_track_length;
  std::set<std::string> placed;
  for (const auto& [id, image] : model.images) placed.insert(image.name);
  for (const fs::path& p : photos)
    if (!placed.count(p.filename().string())) s->unregistered.push_back(p.filename().string());
}

// The photos COLMAP reads: the given folder when every photo is upright and small enough, else
// upright copies downscaled to max_image_size into `copies` (EXIF kept, so that the focal prior holds).
struct ColmapInput {
  fs::path folder;
  std::vector<fs::path> photos;
  bool as_they_are = true;
};
ColmapInput PhotosForColmap(const PrepareOptions& o, const std::vector<fs::path>& photos, const fs::path& copies) {
  ColmapInput in{o.images, photos, true};
  in.as_they_are = std::all_of(photos.begin(), photos.end(), [&](const fs::path& p) {
    const cv::Size s = ReadImageSize(p, ImageCheck::kHeader);
    return std::max(s.width, s.height) <= o.max_image_size && ReadExif(p).orientation == 1;
  });
  if (!in.as_they_are) {
    in.folder = copies;
    DownscaleOptions downscale;
    downscale.images = o.images;
    downscale.out = copies.string();
    downscale.max_size = o.max_image_size;
    in.photos = DownscalePhotos(downscale);
  }
  return in;
}

// The mapper may build several models (sparse/0, 1, ...); the scene is the one with most photos
// (*model gets it). Empty when there is none.
fs::path LargestModel(const fs::path& models, ColmapModel* model) {
  fs::path best;
  for (const auto& entry : fs::directory_iterator(models)) {
    if (!fs::exists(entry.path() / "cameras.bin")) continue;
    ColmapModel m = ReadColmapModel(entry.path());
    if (m.images.size() > model->images.size()) best = entry.path(), *model = std::move(m);
  }
  return best;
}

}  // namespace

PrepareSummary Prepare(const PrepareOptions& o) {
  const StageTimer timer;
  const fs::path out = fs::absolute(o.out);
  if (fs::exists(out) && !(fs::is_directory(out) && fs::is_empty(out)) && !o.force)
    throw Error(Msg() << o.out << ": exists; prepare writes a new scene folder (pass --force to replace it)");
  const std::vector<fs::path> photos = CheckPhotos(o);
  PrepareSummary summary;
  summary.images = o.images;
  summary.out = o.out;
  summary.photos = static_cast<int>(photos.size());

  fs::create_directories(out.parent_path());
  StagedFolder staged{MakeStagingDirectory(out)};
  const fs::path colmap = staged.path / "colmap", models = colmap / "sparse";
  const ColmapInput colmap_input = PhotosForColmap(o, photos, staged.path / "input");
  const fs::path& input = colmap_input.folder;
  const std::vector<fs::path>& used = colmap_input.photos;
  const bool as_they_are = colmap_input.as_they_are;
  const cv::Size used_size = ReadImageSize(used.front(), ImageCheck::kHeader);
  const FocalPriorEstimate prior = EstimateFocalPrior(o.focal_px, used.front(), used_size, "prepare");
  summary.focal_source = prior.source;

  const std::string db = colmap_layout::Database(colmap).string();
  const std::string threads = std::to_string(std::max(1u, std::thread::hardware_concurrency()));
  const std::string refine = summary.photos >= o.refine_from ? "1" : "0";
  const auto run = [&](const std::string& step, const std::vector<std::string>& flags) {
    RunColmap(step, flags, colmap_layout::Log(colmap, step));
  };
  fs::create_directories(models);
  run("feature_extractor", {"--database_path", db, "--image_path", input.string(), "--ImageReader.single_camera", "1",
                            "--ImageReader.camera_model", o.camera_model, "--ImageReader.camera_params",
                            ColmapCameraParams(o.camera_model, prior.focal_px, used_size), "--SiftExtraction.use_gpu", "0",
                            "--SiftExtraction.num_threads", threads, "--SiftExtraction.max_image_size", std::to_string(o.max_image_size),
                            "--SiftExtraction.max_num_features", std::to_string(o.max_num_features)});
  run("exhaustive_matcher", {"--database_path", db, "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads", threads});
  const auto refuse = [&](const std::string& why) {
    summary.refused = why;
    summary.seconds = timer.Seconds();
    if (o.keep_work) {
      ReplaceDirectory(staged.path, fs::path(out.string() + ".refused"));
      staged.path.clear();
    }
    if (!o.report.empty()) WriteFileAtomic(o.report, summary.Json());
    return summary;
  };
  try {
    run("mapper", {"--database_path", db, "--image_path", input.string(), "--output_path", models.string(),
                   "--Mapper.ba_refine_focal_length", refine, "--Mapper.ba_refine_extra_params", refine,
                   "--Mapper.ba_refine_principal_point", "0", "--Mapper.num_threads", threads});
  } catch (const Error&) {
    const std::string reason = MapperReason(colmap_layout::Log(colmap, "mapper"));
    return refuse("COLMAP's mapper registered no photos" + (reason.empty() ? "" : " (" + reason + ")"));
  }
  ColmapModel best_model;
  const fs::path best = LargestModel(models, &best_model);
  if (best.empty()) return refuse("COLMAP's mapper registered no photos");
  Summarize(best_model, photos, &summary);
  if (summary.registered < o.min_registered * summary.photos) {
    std::string names;
    for (size_t i = 0; i < summary.unregistered.size() && i < 5; ++i) names += (i ? ", " : "") + summary.unregistered[i];
    if (summary.unregistered.size() > 5) names += ", ...";
    return refuse(Msg() << "registered " << summary.registered << "/" << summary.photos << " photos, below "
                        << static_cast<int>(100 * o.min_registered + 0.5) << "% (not placed: " << names << ")");
  }
  if (summary.mean_reprojection_error_px > o.max_reprojection_error_px)
    return refuse(Msg() << "mean reprojection error " << summary.mean_reprojection_error_px << " px is above "
                        << o.max_reprojection_error_px << " px");

  // Undistorted to a pinhole camera with a centred principal point (COLMAP crops to keep it so).
  const fs::path dense = staged.path / "dense";
  run("image_undistorter", {"--image_path", input.string(), "--input_path", best.string(), "--output_path", dense.string(),
                            "--output_type", "COLMAP"});
  const ColmapModel pinhole = ReadColmapModel(dense / "sparse");
  const Scene scene = ViewsOfModel(pinhole, {}, (dense / "sparse").string());
  std::vector<LlffRow> rows;
  try {
    rows = PosesBoundsFromScene(scene);
  } catch (const Error& e) {
    return refuse(Msg() << "the undistorted camera does not fit poses_bounds.npy: " << e.what());
  }
  summary.kind = ToString(ClassifySceneKind(scene.views));
  summary.focal_px = scene.views.front().source_camera.fx;
  summary.width = scene.views.front().source_camera.width;
  summary.height = scene.views.front().source_camera.height;

  // The scene folder: images/ holds only the registered photos, so that rows and files pair up.
  fs::rename(dense / "images", staged.path / "images");
  fs::create_directories(staged.path / "sparse");
  fs::rename(dense / "sparse", staged.path / "sparse" / "0");
  WritePosesBounds(rows, staged.path / "poses_bounds.npy");
  fs::remove_all(dense);
  if (!as_they_are) fs::remove_all(input);
  fs::remove(db);
  fs::remove_all(models);
  summary.seconds = timer.Seconds();
  WriteFileAtomic(staged.path / "prepare.json", summary.Json());
  ReplaceDirectory(staged.path, out);
  staged.path.clear();
  if (!o.report.empty()) WriteFileAtomic(o.report, summary.Json());
  return summary;
}

}  // namespace sparsenvs
