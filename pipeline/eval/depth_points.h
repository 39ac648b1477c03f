#pragma once
// Rendered depth scored against the points of a many-photo reconstruction (`prepare` keeps its
// model as <scene>/sparse/0): for each point a test view observes, the depth rendered at the pixel
// the point was observed at against the point's depth in that camera. The reconstruction's frame
// may differ from the scene's by a similarity; depth depends only on its scale, which the camera
// centres of the views both hold give.
#include <map>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "io/camera.h"
#include "io/colmap_model.h"

namespace sparsenvs {

struct DepthReference {
  ColmapModel model;
  std::map<std::string, uint32_t> image_of_name;  // the model's images by file name
  double scale = 1;                                // scene units per model unit
  int shared_views = 0;                            // views of the scene the model holds
  std::string origin;                              // the model's folder
};

// The reference for a scene's views (name, cam_from_world in the scene's frame). Throws Error naming
// `origin` when fewer than 2 of the views are in the model or their centres coincide.
DepthReference MakeDepthReference(ColmapModel model, const std::vector<std::pair<std::string, Rigid3>>& views, const std::string& origin);

struct DepthScore {
  int points = 0;                 // points scored (observed in the view, rendered depth finite and > 0)
  double median_abs_rel = 0;      // median |rendered - point| / point
  double within_10_percent = 0;   // share of points with that ratio below 0.1
  std::vector<double> abs_rel;    // each point's ratio
};

// `depth`: CV_32F, the view rendered at depth.cols x depth.rows (camera depth along the optical axis,
// scene units). A view the model does not hold scores no point.
DepthScore ScoreDepth(const DepthReference& reference, const std::string& view_name, const cv::Mat& depth);
// The scores pooled: every point of every view.
DepthScore PoolDepthScores(const std::vector<DepthScore>& scores);

}  // namespace sparsenvs
