#include "pipeline/sfm/prepare.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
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
  PrepareAttemptsFor(settings);
}

const std::vector<PrepareAttempt>& PrepareAttempts() {
  static const std::vector<PrepareAttempt> attempts = {
      {"default", "COLMAP's defaults", {}, {}, {}},
      {"dense", "denser features (peak threshold 0.001), guided matching, relaxed initial pair",
       {"--SiftExtraction.peak_threshold", "0.001"},
       {"--SiftMatching.guided_matching", "1"},
       {"--Mapper.init_min_num_inliers", "30", "--Mapper.init_min_tri_angle", "4", "--Mapper.abs_pose_min_num_inliers", "12",
        "--Mapper.min_num_matches", "12"}},
  };
  return attempts;
}

std::vector<PrepareAttempt> PrepareAttemptsFor(const std::string& settings) {
  if (settings == "auto") return PrepareAttempts();
  for (const PrepareAttempt& a : PrepareAttempts())
    if (a.key == settings) return {a};
  std::string names = "auto";
  for (const PrepareAttempt& a : PrepareAttempts()) names += (&a == &PrepareAttempts().back() ? " or " : ", ") + a.key;
  throw Error(Msg() << "--settings must be " << names << ", got '" << settings << "'");
}

std::string PrepareSummary::Json() const {
  return json{{"format", "sparsenvs-prepare"}, {"version", 1}, {"images", images}, {"out", out},
              {"status", refused.empty() ? "prepared" : "refused"}, {"refused", refused}, {"photos", photos},
              {"registered", registered}, {"unregistered", unregistered}, {"points", points},
              {"mean_reprojection_error_px", mean_reprojection_error_px}, {"mean_track_length", mean_track_length},
              {"focal_px", focal_px}, {"focal_source", focal_source}, {"width", width}, {"height", height}, {"kind", kind},
              {"settings", settings}, {"attempts", attempts}, {"turned", turned}, {"seconds", seconds}}
             .dump(1) + "\n";
}

namespace {

struct CheckedPhotos {
  std::vector<fs::path> photos;
  cv::Size crop;                 // empty: used uncropped
  std::set<std::string> turned;  // file names of the photos used turned a quarter turn clockwise
};

// The photos, once each decodes and all share one size (one camera per folder). A photo in the
// other orientation than most (portrait among landscape: the camera held upright) is used turned a
// quarter turn clockwise, which makes it the same camera rolled by 90 degrees: a centred principal
// point, square pixels and radial distortion do not change under the turn. Sizes within 2 % of the
// reference photo's (the first in the usual orientation) on each side (one camera's photos, resized
// with rounding or trimmed by a few pixels) count as one: the crop is then the smallest, and the
// photos are used centre-cropped to it. Throws naming the first photo that does not decode or
// differs more.
CheckedPhotos CheckPhotos(const PrepareOptions& o) {
  CheckedPhotos c;
  c.photos = ListImages(o.images);
  const std::vector<fs::path>& photos = c.photos;
  if (static_cast<int>(photos.size()) < o.min_photos)
    throw Error(Msg() << o.images << ": holds " << photos.size() << " photos; prepare reconstructs captures of at least " << o.min_photos
                      << " (for 2-3 photos use `sparsenvs run` or `sparsenvs sfm`)");
  std::vector<cv::Size> sizes;
  for (const fs::path& p : photos) sizes.push_back(ReadImageSize(p));
  const auto portrait = [](const cv::Size& s) { return s.height > s.width; };
  const bool upright = 2 * std::count_if(sizes.begin(), sizes.end(), portrait) > static_cast<std::ptrdiff_t>(sizes.size());
  const size_t reference = std::find_if(sizes.begin(), sizes.end(), [&](const cv::Size& s) { return portrait(s) == upright; }) - sizes.begin();
  const cv::Size first = sizes[reference];
  const auto near = [](int a, int b) { return std::abs(a - b) <= 0.02 * std::min(a, b); };
  cv::Size smallest = first;
  for (size_t i = 0; i < photos.size(); ++i) {
    cv::Size s = sizes[i];
    if (portrait(s) != upright && s.width != s.height) {
      s = cv::Size(s.height, s.width);
      c.turned.insert(photos[i].filename().string());
    }
    if (!near(s.width, first.width) || !near(s.height, first.height))
      throw Error(Msg() << photos[i].string() << ": is " << sizes[i].width << "x" << sizes[i].height << " but " << photos[reference].string()
                        << " is " << first.width << "x" << first.height
                        << "; prepare gives one folder one camera, so its photos must share one size (within 2 % on each side, in "
                           "either orientation)");
    if (s != first) c.crop = cv::Size(std::min(smallest.width, s.width), std::min(smallest.height, s.height)), smallest = c.crop;
  }
  if (!c.turned.empty())
    std::fprintf(stderr,
                 "notice: %s: %zu of %zu photos are %s among %s ones; using them turned a quarter turn clockwise (their cameras "
                 "rolled by 90 degrees)\n",
                 o.images.c_str(), c.turned.size(), photos.size(), upright ? "landscape" : "portrait", upright ? "portrait" : "landscape");
  if (!c.crop.empty())
    std::fprintf(stderr, "notice: %s: the photos differ in size by up to 2 %%; using them centre-cropped to %dx%d\n", o.images.c_str(),
                 c.crop.width, c.crop.height);
  return c;
}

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

// The photos COLMAP reads: the given folder when every photo is upright, small enough and of one
// size, else upright copies turned and cropped as `checked` says and downscaled to max_image_size
// into `copies` (EXIF kept, so that the focal prior holds).
struct ColmapInput {
  fs::path folder;
  std::vector<fs::path> photos;
  bool as_they_are = true;
};
ColmapInput PhotosForColmap(const PrepareOptions& o, const CheckedPhotos& checked, const fs::path& copies) {
  const std::vector<fs::path>& photos = checked.photos;
  const cv::Size crop = checked.crop;
  ColmapInput in{o.images, photos, true};
  in.as_they_are = crop.empty() && checked.turned.empty() && std::all_of(photos.begin(), photos.end(), [&](const fs::path& p) {
    const cv::Size s = ReadImageSize(p, ImageCheck::kHeader);
    return std::max(s.width, s.height) <= o.max_image_size && ReadExif(p).orientation == 1;
  });
  if (!in.as_they_are) {
    in.folder = copies;
    DownscaleOptions downscale;
    downscale.images = o.images;
    downscale.out = copies.string();
    downscale.max_size = o.max_image_size;
    downscale.crop_width = crop.width;
    downscale.crop_height = crop.height;
    downscale.quarter_turn = checked.turned;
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

// COLMAP's features, exhaustive matches and mapper on `in` with one attempt's settings, into
// `colmap` (models under sparse/, logs named after the step and the attempt). Returns why the mapper
// built nothing, or "" when it ran.
std::string RunColmapSteps(const PrepareOptions& o, const ColmapInput& in, int photos, const PrepareAttempt& attempt, const std::string& log_suffix,
                           const fs::path& colmap, std::string* focal_source) {
  const cv::Size size = ReadImageSize(in.photos.front(), ImageCheck::kHeader);
  const FocalPriorEstimate prior = EstimateFocalPrior(o.focal_px, in.photos.front(), size, "prepare");
  *focal_source = prior.source;
  const std::string db = colmap_layout::Database(colmap).string(), models = (colmap / "sparse").string();
  const std::string threads = std::to_string(std::max(1u, std::thread::hardware_concurrency()));
  const std::string refine = photos >= o.refine_from ? "1" : "0";
  const auto run = [&](const std::string& step, std::vector<std::string> flags, const std::vector<std::string>& extra) {
    flags.insert(flags.end(), extra.begin(), extra.end());
    RunColmap(step, flags, colmap_layout::Log(colmap, step + log_suffix));
  };
  fs::remove(db);
  fs::remove_all(models);
  fs::create_directories(models);
  run("feature_extractor",
      {"--database_path", db, "--image_path", in.folder.string(), "--ImageReader.single_camera", "1", "--ImageReader.camera_model",
       o.camera_model, "--ImageReader.camera_params", ColmapCameraParams(o.camera_model, prior.focal_px, size), "--SiftExtraction.use_gpu",
       "0", "--SiftExtraction.num_threads", threads, "--SiftExtraction.max_image_size", std::to_string(o.max_image_size),
       "--SiftExtraction.max_num_features", std::to_string(o.max_num_features)},
      attempt.extraction);
  run("exhaustive_matcher", {"--database_path", db, "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads", threads}, attempt.matching);
  try {
    run("mapper",
        {"--database_path", db, "--image_path", in.folder.string(), "--output_path", models, "--Mapper.ba_refine_focal_length", refine,
         "--Mapper.ba_refine_extra_params", refine, "--Mapper.ba_refine_principal_point", "0", "--Mapper.num_threads", threads},
        attempt.mapping);
  } catch (const Error&) {
    const std::string reason = MapperReason(colmap_layout::Log(colmap, "mapper" + log_suffix));
    return "COLMAP's mapper registered no photos" + (reason.empty() ? "" : " (" + reason + ")");
  }
  return "";
}

// Why the model is not good enough to be a scene: too few photos registered or too large a
// reprojection error ("" when it is).
std::string QualityRefusal(const PrepareOptions& o, const PrepareSummary& s) {
  if (s.registered < o.min_registered * s.photos) {
    std::string names;
    for (size_t i = 0; i < s.unregistered.size() && i < 5; ++i) names += (i ? ", " : "") + s.unregistered[i];
    if (s.unregistered.size() > 5) names += ", ...";
    return Msg() << "registered " << s.registered << "/" << s.photos << " photos, below " << static_cast<int>(100 * o.min_registered + 0.5)
                 << "% (not placed: " << names << ")";
  }
  if (s.mean_reprojection_error_px > o.max_reprojection_error_px)
    return Msg() << "mean reprojection error " << s.mean_reprojection_error_px << " px is above " << o.max_reprojection_error_px << " px";
  return "";
}

// One attempt: COLMAP with its settings, its largest model summarised into *s and held
// to the bars. Returns why it is refused, or "" when the model (its folder in *model) may be a scene.
std::string Attempt(const PrepareOptions& o, const ColmapInput& in, const std::vector<fs::path>& photos, const PrepareAttempt& attempt,
                    const fs::path& colmap, PrepareSummary* s, fs::path* model) {
  s->settings = attempt.name;
  s->registered = s->points = 0;
  s->mean_reprojection_error_px = s->mean_track_length = 0;
  s->unregistered.clear();
  const std::string log_suffix = attempt.key == "default" ? "" : "_" + attempt.key;
  if (std::string why = RunColmapSteps(o, in, s->photos, attempt, log_suffix, colmap, &s->focal_source); !why.empty()) return why;
  ColmapModel m;
  *model = LargestModel(colmap / "sparse", &m);
  if (model->empty()) return "COLMAP's mapper registered no photos";
  Summarize(m, photos, s);
  return QualityRefusal(o, *s);
}

// The model undistorted to a pinhole camera with a centred principal point (COLMAP crops to keep
// it so) and laid out as a scene in `folder`: images/ (only the registered photos, so that rows and
// files pair up), sparse/0, poses_bounds.npy. Returns why the camera cannot be a scene, or "".
std::string LayOutScene(const fs::path& input, const fs::path& model, const fs::path& folder, PrepareSummary* s) {
  const fs::path dense = folder / "dense";
  RunColmap("image_undistorter", {"--image_path", input.string(), "--input_path", model.string(), "--output_path", dense.string(),
                                  "--output_type", "COLMAP"},
            colmap_layout::Log(folder / "colmap", "image_undistorter"));
  const ColmapModel pinhole = ReadColmapModel(dense / "sparse");
  const Scene scene = ViewsOfModel(pinhole, {}, (dense / "sparse").string());
  std::vector<LlffRow> rows;
  try {
    rows = PosesBoundsFromScene(scene);
  } catch (const Error& e) {
    return Msg() << "the undistorted camera does not fit poses_bounds.npy: " << e.what();
  }
  s->kind = ToString(ClassifySceneKind(scene.views));
  s->focal_px = scene.views.front().source_camera.fx;
  s->width = scene.views.front().source_camera.width;
  s->height = scene.views.front().source_camera.height;
  fs::rename(dense / "images", folder / "images");
  fs::create_directories(folder / "sparse");
  fs::rename(dense / "sparse", folder / "sparse" / "0");
  WritePosesBounds(rows, folder / "poses_bounds.npy");
  fs::remove_all(dense);
  return "";
}

}  // namespace

PrepareSummary Prepare(const PrepareOptions& o) {
  const StageTimer timer;
  const fs::path out = fs::absolute(o.out);
  if (fs::exists(out) && !(fs::is_directory(out) && fs::is_empty(out)) && !o.force)
    throw Error(Msg() << o.out << ": exists; prepare writes a new scene folder (pass --force to replace it)");
  const CheckedPhotos checked = CheckPhotos(o);
  const std::vector<fs::path>& photos = checked.photos;
  PrepareSummary summary;
  summary.images = o.images;
  summary.out = o.out;
  summary.photos = static_cast<int>(photos.size());
  summary.turned.assign(checked.turned.begin(), checked.turned.end());

  fs::create_directories(out.parent_path());
  StagedDirectory staged(out);
  const fs::path colmap = staged / "colmap";
  const ColmapInput input = PhotosForColmap(o, checked, staged / "input");
  // A refusal records why (the report, and the work folder with --keep-work) and writes no scene.
  const auto refuse = [&](const std::string& why) {
    summary.refused = why;
    summary.seconds = timer.Seconds();
    if (o.keep_work) staged.CommitTo(out.string() + ".refused");
    if (!o.report.empty()) WriteFileAtomic(o.report, summary.Json());
    return summary;
  };
  fs::path model;
  std::string why;
  const std::vector<PrepareAttempt> attempts = PrepareAttemptsFor(o.settings);
  for (const PrepareAttempt& attempt : attempts) {
    why = Attempt(o, input, photos, attempt, colmap, &summary, &model);
    summary.attempts.push_back(summary.settings + ": " +
                               (why.empty() ? std::string(Msg() << "registered " << summary.registered << "/" << summary.photos
                                                                << ", reprojection error " << summary.mean_reprojection_error_px << " px")
                                            : "refused: " + why));
    if (why.empty()) break;
  }
  if (!why.empty() && attempts.size() > 1)
    why += " (with each of the " + std::to_string(attempts.size()) + " COLMAP settings tried; the report lists them)";
  if (!why.empty()) return refuse(why);
  why = LayOutScene(input.folder, model, staged.path(), &summary);
  if (!why.empty()) return refuse(why);

  if (!input.as_they_are) fs::remove_all(input.folder);
  fs::remove(colmap_layout::Database(colmap));
  fs::remove_all(colmap / "sparse");
  summary.seconds = timer.Seconds();
  WriteFileAtomic(staged / "prepare.json", summary.Json());
  staged.Commit();
  if (!o.report.empty()) WriteFileAtomic(o.report, summary.Json());
  return summary;
}

}  // namespace sparsenvs
