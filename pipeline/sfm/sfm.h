#pragma once
// The sfm stage (docs/design.md §3): COLMAP with few-view settings on 2-3 photos, our few-view solver where
// its mapper places fewer than all of them.
#include <filesystem>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "io/colmap_model.h"
#include "io/scene.h"
#include "pipeline/common/stage_record.h"

namespace sparsenvs {

struct SfmOptions {
  std::string images;                     // folder of photos
  std::string input_video;                // or a video: its sharp frames spread over it (FramesFromVideo), instead of images
  int video_frames = 3;                   // how many frames of input_video
  std::string workspace;
  std::string camera_model = "SIMPLE_RADIAL";
  double focal_px = 0;                    // 0: from EXIF, else 1.2 x the longer side (and say so)
  int max_image_size = 1600;              // photos are downscaled (EXIF kept) to this longest side
  bool refine_focal = false;              // 2-3 views rarely constrain focal; the EXIF prior is kept
  double init_min_tri_angle_deg = 4.0;    // COLMAP's default 16 rejects most 2-3 photo captures
  int init_min_num_inliers = 30;          // COLMAP's default 100
  int max_num_features = 4096;            // SIFT features per photo: half of COLMAP's 8192, 2x faster at 1600 px, as accurate (docs/benchmarks.md)
  // auto: COLMAP's mapper, then our few-view solver on its matches when it places fewer than all
  // photos; colmap: the mapper only; own: the few-view solver only.
  std::string mapper = "auto";
  bool force = false;                     // replace a workspace that holds a different run
  void Check() const;                     // throws sparsenvs::Error
};

// The sfm stage's record: the options that decide the model.
struct SfmRecord {
  std::string camera_model, mapper;
  double focal_px = 0, init_min_tri_angle_deg = 0;
  int max_image_size = 1600, max_num_features = 0, init_min_num_inliers = 0;
  bool refine_focal = false;
  static SfmRecord Of(const SfmOptions& o) {
    return {o.camera_model, o.mapper, o.focal_px, o.init_min_tri_angle_deg, o.max_image_size, o.max_num_features, o.init_min_num_inliers,
            o.refine_focal};
  }
  template <typename F>
  static void Fields(F&& f) {
    f("camera_model", &SfmRecord::camera_model, Recorded::kAlways), f("focal_px", &SfmRecord::focal_px, Recorded::kAlways),
        f("max_image_size", &SfmRecord::max_image_size, Recorded::kAlways),
        f("max_num_features", &SfmRecord::max_num_features, Recorded::kAlways),
        f("refine_focal", &SfmRecord::refine_focal, Recorded::kAlways),
        f("init_min_tri_angle_deg", &SfmRecord::init_min_tri_angle_deg, Recorded::kAlways),
        f("init_min_num_inliers", &SfmRecord::init_min_num_inliers, Recorded::kAlways), f("mapper", &SfmRecord::mapper, Recorded::kAlways);
  }
};

struct SfmSummary {
  int images = 0, registered = 0, points = 0;
  double mean_reprojection_error_px = 0, mean_track_length = 0, seconds = 0;
  double focal_px = 0;        // the model's focal (the prior's, unless bundle adjustment refined it)
  double prior_focal_px = 0;  // the prior the features and the mapper started from
  std::string focal_source;   // how the focal was obtained, in words
  std::string mapper;  // which one produced the model: "colmap" or "few-view solver"
  std::string mapper_runs;  // where COLMAP ran from several focals: which run was kept, in words
};

// A COLMAP model's counts and means, as sfm and prepare report them.
struct ModelStatistics {
  int registered = 0, points = 0;
  double mean_reprojection_error_px = 0, mean_track_length = 0;
};
ModelStatistics SummarizeModel(const ColmapModel& model);

// Where the focal is a guess and there are 3 photos or more, COLMAP's mapper runs once from each of
// these multiples of the longer side: a few photos hold the focal weakly, and where a run ends
// depends on where it started (docs/benchmarks.md, the measurement log).
inline constexpr double kFocalStarts[] = {0.5, 0.8, 1.2, 2.0};
// The run kept among mapper runs (-1 when none registered every one of `images` photos): of those
// that did, and that hold at least half the points of the fullest of them, the lowest mean
// reprojection error (the earlier run on a tie).
int ChooseMapperRun(const std::vector<ModelStatistics>& runs, int images);

// Throws sparsenvs::Error for an unknown COLMAP camera model, a negative focal, photos smaller than
// 64 px or fewer than 100 SIFT features (the options sfm and prepare share).
void CheckColmapPhotoOptions(const std::string& camera_model, double focal_px, int max_image_size, int max_num_features);

// The focal prior of photos of `size` whose first is `photo`: the user's (> 0), the EXIF one, or a
// guess of 1.2 x the longer side, with a notice on stderr prefixed by `stage`.
struct FocalPriorEstimate {
  double focal_px = 0;
  std::string source;  // where it came from, in words
  bool guessed = false;  // neither the user's nor the EXIF's
};
FocalPriorEstimate EstimateFocalPrior(double user_focal_px, const std::filesystem::path& photo, const cv::Size& size, const char* stage);
// COLMAP's --ImageReader.camera_params for `camera_model`: the focal (twice for the models with fx
// and fy), the image centre, distortion zero.
std::string ColmapCameraParams(const std::string& camera_model, double focal_px, const cv::Size& size);

// Writes <ws>/images, <ws>/colmap/{database.db, sparse/0, logs/<step>.log}. Throws when COLMAP
// fails or registers fewer than all photos, naming the log to read.
SfmSummary RunSfm(const SfmOptions& options);

}  // namespace sparsenvs
