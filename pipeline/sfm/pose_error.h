#pragma once
// Pose accuracy against reference cameras (docs/design.md §5): Umeyama similarity on the camera centres,
// then per view the rotation error (deg), the centre error (% of the reference extent) and the focal
// error (%).
#include <string>
#include <vector>

#include "io/scene.h"

namespace sparsenvs {

struct PoseError {
  std::string name;
  double rotation_deg = 0, centre_percent = 0, focal_percent = 0;
  // Largest error of this view's rotation relative to each other view (R_i R_j^T against the
  // reference's): free of the alignment, whose rotation is poorly fixed by near-collinear centres.
  double relative_rotation_deg = 0;
};

// Views are matched by name; at least 3 must match (2 for a pair, aligned by centres and the mean
// rotation). Focal is compared at the same image width. Throws sparsenvs::Error when too few match.
std::vector<PoseError> ComparePoses(const Scene& estimated, const Scene& reference);

// A reference scene from an LLFF poses_bounds.npy whose rows belong to `names` (in order); the
// cameras are at the rows' hwf.
Scene ReferenceFromPosesBounds(const std::string& poses_bounds, const std::vector<std::string>& names);

struct PoseErrorOptions {
  std::string workspace;
  std::string reference;  // poses_bounds.npy
  std::string names;      // file with one name per row; default: the sorted images in images/ beside the reference
  void Check() const;
};

// `sparsenvs pose-error`: the workspace's cameras against the reference rows, as CSV
// (view,rotation_deg,centre_percent,focal_percent,relative_rotation_deg), one line per matched view.
std::string PoseErrorCsv(const PoseErrorOptions& options);

}  // namespace sparsenvs
