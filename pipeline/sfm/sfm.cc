#include "pipeline/sfm/sfm.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "io/digest.h"
#include "io/exif.h"
#include "io/image_io.h"
#include "pipeline/common/colmap_runner.h"
#include "pipeline/common/photos.h"
#include "pipeline/common/stage.h"
#include "pipeline/sfm/few_view_sfm.h"
#include "pipeline/sfm/video_frames.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;
namespace {

std::string Number(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.10g", v);
  return buffer;
}

}  // namespace

void CheckColmapPhotoOptions(const std::string& camera_model, double focal_px, int max_image_size, int max_num_features) {
  if (ColmapModelId(camera_model) < 0) throw Error(Msg() << "unknown --camera-model '" << camera_model << "'");
  if (focal_px < 0) throw Error("--focal-px must be positive (or 0 for the EXIF focal)");
  if (max_image_size < 64) throw Error("--max-image-size must be at least 64");
  if (max_num_features < 100) throw Error("--max-num-features must be at least 100");
}

void SfmOptions::Check() const {
  if (images.empty() && input_video.empty()) throw Error("missing --images (or --input-video)");
  if (!images.empty() && !input_video.empty()) throw Error("give --images or --input-video, not both");
  if (video_frames < 2) throw Error("--video-frames must be at least 2");
  if (workspace.empty()) throw Error("missing --workspace");
  CheckColmapPhotoOptions(camera_model, focal_px, max_image_size, max_num_features);
  if (mapper != "auto" && mapper != "colmap" && mapper != "own") throw Error(Msg() << "--mapper must be auto, colmap or own, not '" << mapper << "'");
  if (init_min_tri_angle_deg <= 0 || init_min_num_inliers < 8) throw Error("need --init-min-tri-angle > 0 and --init-min-num-inliers >= 8");
}

FocalPriorEstimate EstimateFocalPrior(double user_focal_px, const fs::path& photo, const cv::Size& size, const char* stage) {
  if (user_focal_px > 0) return {user_focal_px, "user (--focal-px)"};
  const FocalEstimate exif = FocalFromExif(ReadExif(photo), size.width, size.height);
  if (exif.source != FocalSource::kNone) return {exif.focal_px, std::string(ToString(exif.source)) + ": " + exif.explanation};
  const double guess = 1.2 * std::max(size.width, size.height);
  std::fprintf(stderr, "%s: notice: %s has no usable EXIF focal; guessing %.1f px (1.2 x the longer side)\n", stage, photo.filename().c_str(), guess);
  return {guess, "guess 1.2 x longer side (" + exif.explanation + ")", true};
}

std::string ColmapCameraParams(const std::string& camera_model, double focal_px, const cv::Size& size) {
  const int model_id = ColmapModelId(camera_model);
  std::vector<double> params = {focal_px};
  if (model_id == 1 || model_id == 4) params.push_back(focal_px);  // fx, fy
  params.push_back(0.5 * size.width);
  params.push_back(0.5 * size.height);
  params.resize(ColmapModelNumParams(model_id), 0.0);
  std::string text;
  for (double p : params) text += (text.empty() ? "" : ",") + Number(p);
  return text;
}

namespace {

// The photos' digests, once the folder is known to hold 2 or more distinct photos of one size and
// the workspace no other run's scene: refused before anything is written.
std::map<std::string, std::string> CheckPhotos(const SfmOptions& o, const Workspace& ws) {
  const std::vector<fs::path> photos = ListImages(o.images);
  if (photos.size() < 2) throw Error(Msg() << o.images << ": holds " << photos.size() << " photo; sfm needs at least 2");
  std::map<std::string, fs::path> by_digest;
  std::optional<cv::Size> size;
  const std::map<std::string, std::string> inputs = PhotoDigests(photos);
  for (const fs::path& p : photos) {
    const std::string& digest = inputs.at(p.string());
    if (by_digest.count(digest)) throw Error(Msg() << p.string() << ": is identical to " << by_digest[digest].string() << "; remove one of them");
    by_digest[digest] = p;
    const cv::Size s = ReadImageSize(p);
    if (size && s != *size)
      throw Error(Msg() << p.string() << ": is " << s.width << "x" << s.height << " but " << photos.front().string() << " is "
                        << size->width << "x" << size->height << "; sfm shares one camera between photos of one size");
    size = s;
  }
  if (const auto previous = ws.ReadStage(StageName::kSfm); previous && previous->inputs != inputs && !o.force)
    throw Error(Msg() << o.workspace << ": holds an sfm run of other photos; use a new workspace or pass --force to replace it");
  if (ws.ReadStage(StageName::kImport) && !o.force)
    throw Error(Msg() << o.workspace << ": holds an imported scene; use a new workspace or pass --force to replace it");
  return inputs;
}

// COLMAP into a staged colmap/ folder: the workspace's images and model change only when the whole
// stage succeeds. A failed run's folder becomes colmap/ when there is no earlier model, else
// colmap.failed/ (the earlier model stays), so that the logs it names can be read.
class ColmapRun {
 public:
  // refine_focal: the user's --refine-focal, or a focal that is only a guess.
  ColmapRun(const Workspace& ws, const SfmOptions& o, bool refine_focal, const std::map<std::string, std::string>& inputs,
            const fs::path& staged_images, const StageTimer& timer)
      : ws_(ws),
        o_(o),
        inputs_(inputs),
        staged_images_(staged_images),
        refine_focal_(refine_focal),
        timer_(timer),
        staged_(ws.ColmapDir()),
        sparse_(colmap_layout::Sparse(staged_.path())),
        db_(colmap_layout::Database(staged_.path()).string()),
        threads_(std::to_string(std::max(1u, std::thread::hardware_concurrency()))) {
    fs::create_directories(sparse_.parent_path());
    const auto previous = ws.ReadStage(StageName::kSfm);
    has_model_ = previous && previous->status == "done";
  }

  void Commit() { staged_.Commit(); }
  const fs::path& sparse() const { return sparse_; }
  json& steps() { return steps_; }
  json Params() const { return RecordParams(SfmRecord::Of(o_)); }

  // Keeps the failed run's logs where the message says, records the failure, and throws.
  [[noreturn]] void Fail(std::string message) {
    const fs::path failed_dir = has_model_ ? ws_.FailedColmapDir() : ws_.ColmapDir();
    std::error_code ignored;
    fs::remove_all(sparse_, ignored);
    const std::string staged = staged_.path().string();
    staged_.CommitTo(failed_dir);
    for (size_t at; (at = message.find(staged)) != std::string::npos;) message.replace(at, staged.size(), failed_dir.string());
    if (!has_model_) {
      StageRecord record = DoneRecord(ws_, Params(), inputs_, {}, timer_);
      record.status = "failed";
      record.message = message;
      ws_.WriteStage(StageName::kSfm, record);
    }
    throw Error(message);
  }

  // One COLMAP step; `name` (the step's own by default) names its log and its entry in the record.
  void Run(const std::string& step, const std::vector<std::string>& flags, const std::string& name = "", const std::string& what = "") {
    const std::string key = name.empty() ? step : name;
    std::printf("sfm: colmap %s%s\n", step.c_str(), what.c_str());  // a step takes seconds to minutes: say which one runs
    std::fflush(stdout);
    const ProcessResult r = RunColmap(step, flags, colmap_layout::Log(staged_.path(), key));
    steps_[key] = {{"exit_status", r.exit_status}, {"seconds", r.seconds}};
  }

  void Features(const std::string& camera_params) {
    try {
      Run("feature_extractor", {"--database_path", db_, "--image_path", staged_images_.string(), "--ImageReader.single_camera", "1",
                                "--ImageReader.camera_model", o_.camera_model, "--ImageReader.camera_params", camera_params,
                                "--SiftExtraction.use_gpu", "0", "--SiftExtraction.num_threads", threads_, "--SiftExtraction.max_image_size",
                                std::to_string(o_.max_image_size), "--SiftExtraction.max_num_features", std::to_string(o_.max_num_features)});
      Run("exhaustive_matcher", {"--database_path", db_, "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads", threads_,
                                 "--SiftMatching.guided_matching", "1"});
    } catch (const Error& e) {
      Fail(e.what());
    }
  }

  // COLMAP's mapper with few-view settings, once from each focal in `starts` (px). With several,
  // the database's start is set before each run and put back to `prior_px` after; run k writes
  // mapper_runs/k/ and logs/mapper_k.log, and the one ChooseMapperRun keeps becomes sparse/0 (its
  // log logs/mapper.log). Returns what it did ("" when not run: --mapper own).
  std::string Mapper(const std::vector<double>& starts, double prior_px, SfmSummary* summary) {
    if (o_.mapper == "own") return "";
    const std::string refine = refine_focal_ ? "1" : "0";
    const bool several = starts.size() > 1;
    std::vector<ModelStatistics> runs(starts.size());
    std::vector<fs::path> outputs;
    json records = json::array();
    bool failed = false;
    for (size_t k = 0; k < starts.size(); ++k) {
      outputs.push_back(several ? staged_.path() / "mapper_runs" / std::to_string(k) : sparse_.parent_path());
      fs::create_directories(outputs.back());
      json record = {{"start_focal_px", starts[k]}};
      try {
        if (several) SetDatabaseFocal(db_, starts[k]);
        Run("mapper",
            {"--database_path", db_, "--image_path", staged_images_.string(), "--output_path", outputs.back().string(),
             "--Mapper.init_min_num_inliers", std::to_string(o_.init_min_num_inliers), "--Mapper.init_min_tri_angle",
             Number(o_.init_min_tri_angle_deg), "--Mapper.abs_pose_min_num_inliers", "15", "--Mapper.min_num_matches", "15",
             "--Mapper.ba_refine_focal_length", refine, "--Mapper.ba_refine_extra_params", refine, "--Mapper.ba_refine_principal_point",
             "0", "--Mapper.multiple_models", "0", "--Mapper.num_threads", threads_},
            several ? "mapper_" + std::to_string(k) : "mapper",
            several ? " from focal " + Number(starts[k]) + " px (" + std::to_string(k + 1) + "/" + std::to_string(starts.size()) + ")" : "");
        if (fs::exists(outputs.back() / "0" / "cameras.bin")) {
          const ColmapModel model = ReadColmapModel(outputs.back() / "0");
          runs[k] = SummarizeModel(model);
          if (!model.cameras.empty()) record["focal_px"] = CameraFromColmap(model.cameras.begin()->second).fx;
        }
      } catch (const Error& e) {
        if (o_.mapper == "colmap" && !several) Fail(e.what());
        failed = true;
      }
      record.update({{"registered", runs[k].registered}, {"points", runs[k].points},
                     {"mean_reprojection_error_px", runs[k].mean_reprojection_error_px}});
      records.push_back(record);
    }
    const int chosen = ChooseMapperRun(runs, summary->images);
    if (several) {
      SetDatabaseFocal(db_, prior_px);
      const std::string kept = "mapper_" + std::to_string(std::max(chosen, 0));
      std::error_code missing;  // no log where a run failed before COLMAP started
      fs::copy_file(colmap_layout::Log(staged_.path(), kept), colmap_layout::Log(staged_.path(), "mapper"), fs::copy_options::overwrite_existing,
                    missing);
      steps_["mapper"] = steps_[kept];
      if (chosen >= 0) {
        records[chosen]["chosen"] = true;
        fs::rename(outputs[chosen] / "0", sparse_);
        summary->mapper_runs = "the lowest reprojection error of " + std::to_string(starts.size()) + " mapper runs from " +
                               Number(starts.front()) + "-" + Number(starts.back()) + " px";
        // Runs that placed every photo and ended far apart: these photos leave the focal open (a
        // sideways capture with parallel views hardly fixes it), which the user should hear.
        double low = 0, high = 0;
        for (size_t k = 0; k < runs.size(); ++k) {
          if (runs[k].registered < summary->images || !records[k].contains("focal_px")) continue;
          const double f = records[k]["focal_px"];
          low = low == 0 ? f : std::min(low, f), high = std::max(high, f);
        }
        if (high > 1.2 * low)
          std::fprintf(stderr,
                       "sfm: notice: these photos fix the focal poorly: mapper runs that placed every photo ended at %.0f-%.0f px "
                       "(kept: %.0f px); if the focal is known, give --focal-px\n",
                       low, high, records[chosen]["focal_px"].get<double>());
      }
      steps_["mapper_runs"] = records;
    }
    for (const ModelStatistics& run : runs) summary->registered = std::max(summary->registered, run.registered);
    if (chosen >= 0) summary->registered = runs[chosen].registered;
    const std::string outcome = failed && summary->registered == 0 ? "colmap mapper failed"
                                                                    : "colmap mapper registered " + std::to_string(summary->registered) + "/" +
                                                                          std::to_string(summary->images) + " photos";
    if (chosen < 0 && o_.mapper == "colmap")
      Fail(outcome + "; see " + colmap_layout::Log(staged_.path(), "mapper").string() + " (--mapper auto tries the few-view solver)");
    return outcome;
  }

  // Our own few-view solver on COLMAP's matches, written as sparse/0 in COLMAP's format.
  void FewViewSolver(const std::string& colmap_outcome, SfmSummary* summary) {
    if (!colmap_outcome.empty()) std::fprintf(stderr, "sfm: %s; trying the few-view solver on its matches\n", colmap_outcome.c_str());
    const StageTimer solve_timer;
    FewViewSfmOptions few;
    few.refine_focal = refine_focal_;
    const FewViewSfmResult solved = SolveFewViews(ReadMatchDatabase(db_), few);
    steps_["few_view_solver"] = {{"registered", solved.model.images.size()}, {"seconds", solve_timer.Seconds()}};
    std::string unplaced;
    for (const std::string& u : solved.unregistered) unplaced += (unplaced.empty() ? "" : "; ") + u;
    if (solved.model.images.size() < static_cast<size_t>(summary->images))
      Fail((colmap_outcome.empty() ? "" : colmap_outcome + " (see " + colmap_layout::Log(staged_.path(), "mapper").string() + "); ") +
           "the few-view solver placed " + std::to_string(solved.model.images.size()) + "/" + std::to_string(summary->images) +
           " photos: " + unplaced);
    std::error_code ignored;
    fs::remove_all(sparse_, ignored);
    fs::create_directories(sparse_);
    WriteColmapModelBinary(solved.model, sparse_);
    summary->mapper = "few-view solver";
  }

 private:
  const Workspace& ws_;
  const SfmOptions& o_;
  const std::map<std::string, std::string>& inputs_;
  const fs::path staged_images_;
  const bool refine_focal_;
  const StageTimer& timer_;
  StagedDirectory staged_;
  const fs::path sparse_;
  const std::string db_, threads_;
  bool has_model_ = false;
  json steps_ = json::object();
};

}  // namespace

int ChooseMapperRun(const std::vector<ModelStatistics>& runs, int images) {
  int fullest = 0;
  for (const ModelStatistics& run : runs)
    if (run.registered >= images) fullest = std::max(fullest, run.points);
  int chosen = -1;
  for (size_t k = 0; k < runs.size(); ++k) {
    const ModelStatistics& run = runs[k];
    if (run.registered < images || run.points == 0 || 2 * run.points < fullest) continue;
    if (chosen < 0 || run.mean_reprojection_error_px < runs[chosen].mean_reprojection_error_px) chosen = static_cast<int>(k);
  }
  return chosen;
}

ModelStatistics SummarizeModel(const ColmapModel& model) {
  ModelStatistics s;
  s.registered = static_cast<int>(model.images.size());
  s.points = static_cast<int>(model.points3d.size());
  for (const auto& [id, p] : model.points3d) {
    s.mean_reprojection_error_px += p.error / model.points3d.size();
    s.mean_track_length += static_cast<double>(p.track.size()) / model.points3d.size();
  }
  return s;
}

SfmSummary RunSfm(const SfmOptions& options) {
  SfmOptions o = options;
  if (!o.input_video.empty()) o.images = FramesFromVideo(o.workspace, o.input_video, o.video_frames).string();
  const StageStart start(o.workspace);
  const Workspace& ws = start.ws;
  const std::map<std::string, std::string> inputs = CheckPhotos(o, ws);

  // The photos as used, downscaled with EXIF kept; staged, then swapped in.
  fs::create_directories(ws.root());
  StagedDirectory staged_images(ws.ImagesDir());
  DownscaleOptions downscale;
  downscale.images = o.images;
  downscale.out = staged_images.path().string();
  downscale.max_size = o.max_image_size;
  const std::vector<fs::path> used = DownscalePhotos(downscale);
  const cv::Size used_size = ReadImageSize(used.front());
  SfmSummary summary;
  summary.images = static_cast<int>(inputs.size());
  const FocalPriorEstimate prior = EstimateFocalPrior(o.focal_px, used.front(), used_size, "sfm");
  summary.focal_px = summary.prior_focal_px = prior.focal_px;
  summary.focal_source = prior.source;
  // A guessed focal is off by tens of percent on phone photos, and the poses with it; bundle
  // adjustment then refines it (and the distortion), and COLMAP's mapper runs from each of
  // kFocalStarts: a single run from the guess ends far off on some validation triples where one of
  // the other starts does not (docs/benchmarks.md, the measurement log).
  const bool refine = o.refine_focal || prior.guessed;
  // Two photos hold the focal hardly at all: several runs differ by noise, and the lowest error
  // chose worse than the one run from the guess on the validation pairs.
  const bool several_starts = prior.guessed && summary.images >= 3;
  if (several_starts)
    std::fprintf(stderr, "sfm: notice: bundle adjustment refines the guessed focal, from %zu starts (%s-%s x the longer side; --focal-px F fixes it instead)\n",
                 std::size(kFocalStarts), Number(kFocalStarts[0]).c_str(), Number(kFocalStarts[std::size(kFocalStarts) - 1]).c_str());
  else if (prior.guessed)
    std::fprintf(stderr, "sfm: notice: bundle adjustment refines the guessed focal, which two photos fix poorly (--focal-px F fixes it instead)\n");

  ColmapRun colmap(ws, o, refine, inputs, staged_images.path(), start.timer);
  colmap.Features(ColmapCameraParams(o.camera_model, summary.focal_px, used_size));
  std::vector<double> starts = {summary.focal_px};
  if (several_starts) {
    starts.clear();
    for (double ratio : kFocalStarts) starts.push_back(ratio * std::max(used_size.width, used_size.height));
  }
  const std::string colmap_outcome = colmap.Mapper(starts, summary.prior_focal_px, &summary);
  summary.mapper = "colmap";
  if (summary.registered < summary.images) colmap.FewViewSolver(colmap_outcome, &summary);
  const ColmapModel model = ReadColmapModel(colmap.sparse());
  const ModelStatistics statistics = SummarizeModel(model);
  if (refine && !model.cameras.empty()) {
    summary.focal_px = CameraFromColmap(model.cameras.begin()->second).fx;
    summary.focal_source = summary.mapper == "colmap" && !summary.mapper_runs.empty()
                               ? "refined by bundle adjustment, " + summary.mapper_runs + " (" + prior.source + ")"
                               : "refined by bundle adjustment from " + Number(summary.prior_focal_px) + " px (" + prior.source + ")";
  }
  summary.registered = statistics.registered;
  summary.points = statistics.points;
  summary.mean_reprojection_error_px = statistics.mean_reprojection_error_px;
  summary.mean_track_length = statistics.mean_track_length;
  staged_images.Commit();
  colmap.Commit();
  std::error_code ignored;
  fs::remove_all(ws.FailedColmapDir(), ignored);
  summary.seconds = start.timer.Seconds();
  StageRecord record = DoneRecord(ws, colmap.Params(), inputs, {ws.ImagesDir(), ws.SparseDir()}, start.timer);
  record.versions["colmap"] = ColmapVersion();
  record.message = "focal " + Number(summary.focal_px) + " px, " + summary.focal_source + "; registered " +
                   std::to_string(summary.registered) + "/" + std::to_string(summary.images) + " by " +
                   (summary.mapper == "colmap" ? "COLMAP's mapper" : "the " + summary.mapper) +
                   (colmap_outcome.empty() || summary.mapper == "colmap" ? "" : " (" + colmap_outcome + ")") + "; steps " +
                   colmap.steps().dump();
  ws.WriteStage(StageName::kSfm, record);
  return summary;
}

}  // namespace sparsenvs
