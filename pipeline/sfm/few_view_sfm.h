#pragma once
// Our own reconstruction of 2-3 photos from COLMAP's verified matches, for when COLMAP's mapper
// gives up (it wants an initial pair with many inliers and a wide angle): the essential matrix of
// the best pair (OpenCV, RANSAC), triangulation, PnP for the third photo, then Ceres bundle
// adjustment with the focal length held at its prior (or refined under a soft prior). The result is
// a COLMAP model, so every later stage reads one format.
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "io/colmap_model.h"

namespace sparsenvs {

// What the solver needs from COLMAP's database.db.
struct MatchDatabase {
  struct Image {
    uint32_t image_id = 0, camera_id = 0;
    std::string name;
    std::vector<Eigen::Vector2d> keypoints;  // COLMAP pixel convention (pixel centres at +0.5)
  };
  std::map<uint32_t, ColmapCamera> cameras;
  std::map<uint32_t, Image> images;
  // (smaller image id, larger image id) -> keypoint index pairs: the geometrically verified
  // inliers (two_view_geometries), or the raw matches where verification kept none.
  std::map<std::pair<uint32_t, uint32_t>, std::vector<std::pair<uint32_t, uint32_t>>> matches;
};
// Throws sparsenvs::Error naming the file when it is missing or not a COLMAP 3.x database.
MatchDatabase ReadMatchDatabase(const std::filesystem::path& database);
// Sets the focal every camera of database.db starts from (COLMAP's mapper reads it from there),
// keeping the principal point and distortion. Models 0-4 only (those later stages read).
void SetDatabaseFocal(const std::filesystem::path& database, double focal_px);

struct FewViewSfmOptions {
  bool refine_focal = false;          // as SfmOptions: measured worse with 2-3 views (docs/benchmarks.md)
  double focal_prior_sigma = 0.05;    // relative standard deviation of the focal prior when refined
  double max_reprojection_px = 4.0;   // observations beyond this are dropped after each adjustment
  double min_triangulation_angle_deg = 0.5;
  int min_pair_inliers = 15;          // essential-matrix inliers needed for the first pair
  int min_pnp_inliers = 12;           // 2-D/3-D inliers needed to add a further photo
  uint64_t seed = 0;                  // RANSAC's random draws (OpenCV's RNG)
};

struct FewViewSfmResult {
  ColmapModel model;
  std::vector<std::string> unregistered;  // photos it could not place, with the reason
  double mean_reprojection_px = 0;
};

// Solves for every photo it can; `model` holds those it placed. Throws only on a broken database.
FewViewSfmResult SolveFewViews(const MatchDatabase& database, const FewViewSfmOptions& options);

}  // namespace sparsenvs
