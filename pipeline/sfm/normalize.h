#pragma once
// The normalize stage: the COLMAP model in LLFF's conventions, recentred and rescaled.
#include <Eigen/Core>
#include <set>
#include <string>

#include "io/colmap_model.h"
#include "io/scene.h"
#include "io/workspace.h"

namespace sparsenvs {

struct NormalizeOptions {
  std::string workspace;
  void Check() const;
};

// The model's images as views in COLMAP's frame, sorted by name, with near / far from the 0.1 / 99.9
// percentile depths of the points each one observes (as LLFF's imgs2poses). `test_names` (photos
// added by `register`) are test views; their far bound is widened to the 99.9 percentile depth of
// the model's points inside their frustum. Throws naming `origin` for an image that sees < 2 points.
Scene ViewsOfModel(const ColmapModel& model, const std::set<std::string>& test_names, const std::string& origin);

// <ws>/colmap/sparse/0 -> <ws>/scene/{cameras.json, poses_bounds.npy, views.json,
// normalization.json}: per-image near/far from the 0.1 / 99.9 percentile depths of the points it
// sees (as LLFF's imgs2poses), then the poses recentred on their average camera and scaled so that
// the smallest near bound is 1 / 0.75 (as LLFF's loader); the similarity is kept in normalization.json.
// Photos added by `register` are test views and take no part in the recentring and rescaling; their
// far bound is widened to the 99.9 percentile depth of the model's points inside their frustum.
Scene Normalize(const NormalizeOptions& options);

// The similarity normalize (or import) recorded: x_scene = scene_from_photos * x_photos, where the
// photos' frame is the sfm model's (or an imported scene's own) and lengths grow by `scale`.
struct Normalization {
  Eigen::Matrix4d scene_from_photos = Eigen::Matrix4d::Identity();
  double scale = 1;
};
// Reads <ws>/scene/normalization.json; throws naming the file when it is missing or not valid.
Normalization ReadNormalization(const Workspace& ws);

}  // namespace sparsenvs
