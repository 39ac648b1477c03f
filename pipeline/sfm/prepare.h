#pragma once
// `sparsenvs prepare`: a folder of many photos (a capture of 8 or more) made into an LLFF scene
// folder that `eval-llff`, `import-llff` and `train --scene` read: COLMAP with its default settings
// (and, where they build no acceptable model, once more with denser features and a relaxed initial
// pair), undistortion to a pinhole camera, poses and per-photo bounds from the points.
#include <string>
#include <vector>

namespace sparsenvs {

struct PrepareOptions {
  std::string images;                     // folder of photos, one camera
  std::string out;                        // the scene folder to write (must not exist unless --force)
  std::string report;                     // also write the report (prepared or refused) here as JSON
  std::string camera_model = "SIMPLE_RADIAL";
  double focal_px = 0;                    // 0: from EXIF, else 1.2 x the longer side (and say so)
  int max_image_size = 1600;              // photos are downscaled (EXIF kept) to this longest side
  int max_num_features = 8192;            // COLMAP's default
  int min_photos = 8;                     // fewer photos: use `run` / `sfm`, made for 2-3
  int refine_from = 10;                   // focal and distortion are refined from this many photos on
  double min_registered = 0.8;            // refuse when fewer than this share of the photos are placed
  double max_reprojection_error_px = 1.5; // refuse when the mean reprojection error is larger
  std::string settings = "auto";          // COLMAP's: "default", "dense" (PrepareAttempts), or "auto": each in turn until one makes a scene
  bool force = false;                     // replace an existing scene folder
  bool keep_work = false;                 // a refused capture's COLMAP folder stays as <out>.refused/ (logs, database, models)
  void Check() const;                     // throws sparsenvs::Error
};

struct PrepareSummary {
  std::string images, out;
  int photos = 0, registered = 0, points = 0, width = 0, height = 0;
  double mean_reprojection_error_px = 0, mean_track_length = 0, focal_px = 0, seconds = 0;
  std::string focal_source, kind;      // kind: "forward-facing" or "object" (ClassifySceneKind)
  std::string settings;                // the COLMAP settings whose model this reports
  std::vector<std::string> attempts;   // one line per settings tried: what it registered, or why it was refused
  std::vector<std::string> unregistered;
  std::vector<std::string> turned;     // photos used turned a quarter turn clockwise (the other orientation than most)
  std::string refused;                 // empty when prepared; else why, in one line
  std::string Json() const;            // the report
};

// COLMAP's settings for one attempt: flags added to its feature extraction, matching and mapping.
struct PrepareAttempt {
  std::string key;   // as --settings names it
  std::string name;  // as the report describes it
  std::vector<std::string> extraction, matching, mapping;
};
// The settings `prepare` tries in turn: COLMAP's defaults; then, for photos with few strong corners
// (small photos of smooth objects: ~200 SIFT features at 400 px), a lower peak threshold (3-4x the
// features), guided matching and an initial pair from fewer inliers at a smaller angle. Both
// face the same refusal bars.
const std::vector<PrepareAttempt>& PrepareAttempts();
// The attempts --settings asks for, in the order they are tried.
std::vector<PrepareAttempt> PrepareAttemptsFor(const std::string& settings);

// Writes <out>/{images/ (undistorted, pinhole), poses_bounds.npy (row i: the i-th image by name, in
// COLMAP's frame as imgs2poses writes it), sparse/0 (the undistorted model), colmap/logs/,
// prepare.json}, staged beside <out> and renamed into place only when the scene is accepted.
// Throws sparsenvs::Error for bad input (missing folder, too few photos, mixed sizes, a photo that
// does not decode): nothing is written. A capture that COLMAP cannot reconstruct well enough is
// refused: the returned summary says why, and nothing is left beside <out>.
PrepareSummary Prepare(const PrepareOptions& options);

}  // namespace sparsenvs
