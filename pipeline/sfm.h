#pragma once
// The sfm and normalize stages (DESIGN §3): COLMAP with few-view settings on 2-3 photos, then the
// COLMAP model in LLFF's conventions, recentred and rescaled.
#include <string>
#include <vector>

#include "io/scene.h"

namespace sparsenvs {

struct SfmOptions {
  std::string images;                     // folder of photos
  std::string workspace;
  std::string camera_model = "SIMPLE_RADIAL";
  double focal_px = 0;                    // 0: from EXIF, else 1.2 x the longer side (and say so)
  int max_image_size = 1600;              // photos are downscaled (EXIF kept) to this longest side
  bool refine_focal = false;              // 2-3 views rarely constrain focal; the EXIF prior is kept
  double init_min_tri_angle_deg = 4.0;    // COLMAP's default 16 rejects most 2-3 photo captures
  int init_min_num_inliers = 30;          // COLMAP's default 100
  int max_num_features = 4096;            // SIFT features per photo: half of COLMAP's 8192, 2x faster at 1600 px, as accurate (README)
  // auto: COLMAP's mapper, then our few-view solver on its matches when it places fewer than all
  // photos; colmap: the mapper only; own: the few-view solver only.
  std::string mapper = "auto";
  bool force = false;                     // replace a workspace that holds a different run
  void Check() const;                     // throws sparsenvs::Error
};

struct SfmSummary {
  int images = 0, registered = 0, points = 0;
  double mean_reprojection_error_px = 0, mean_track_length = 0, focal_px = 0, seconds = 0;
  std::string focal_source;
  std::string mapper;  // which one produced the model: "colmap" or "few-view solver"
};

// Writes <ws>/images, <ws>/colmap/{database.db, sparse/0, logs/<step>.log}. Throws when COLMAP
// fails or registers fewer than all photos, naming the log to read.
SfmSummary RunSfm(const SfmOptions& options);

struct RegisterOptions {
  std::string workspace;
  std::string images;   // further photos (e.g. held-out evaluation targets)
  void Check() const;
};

// Registers further photos into the fixed sfm model (COLMAP feature_extractor on the new photos with
// the model's camera, exhaustive_matcher, image_registrator: no bundle adjustment, so the original
// cameras do not move). The new photos become test views at normalize. Returns their names.
std::vector<std::string> RegisterPhotos(const RegisterOptions& options);

struct NormalizeOptions {
  std::string workspace;
  void Check() const;
};

// <ws>/colmap/sparse/0 -> <ws>/scene/{cameras.json, poses_bounds.npy, views.json,
// normalization.json}: per-image near/far from the 0.1 / 99.9 percentile depths of the points it
// sees (as LLFF's imgs2poses), then the poses recentred on their average camera and scaled so that
// the smallest near bound is 1 / 0.75 (as LLFF's loader); the similarity is kept in normalization.json.
// Photos added by `register` are test views and take no part in the recentring and rescaling; their
// far bound is widened to the 99.9 percentile depth of the model's points inside their frustum.
Scene Normalize(const NormalizeOptions& options);

}  // namespace sparsenvs
