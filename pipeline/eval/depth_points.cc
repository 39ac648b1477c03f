#include "pipeline/eval/depth_points.h"

#include <algorithm>
#include <cmath>

#include "io/check.h"

namespace sparsenvs {
namespace {

DepthScore Summarise(std::vector<double> abs_rel) {
  DepthScore s;
  s.points = static_cast<int>(abs_rel.size());
  if (abs_rel.empty()) return s;
  s.within_10_percent = static_cast<double>(std::count_if(abs_rel.begin(), abs_rel.end(), [](double r) { return r < 0.1; })) / abs_rel.size();
  std::vector<double> sorted = abs_rel;
  const size_t mid = sorted.size() / 2;
  std::nth_element(sorted.begin(), sorted.begin() + mid, sorted.end());
  s.median_abs_rel = sorted[mid];
  if (sorted.size() % 2 == 0) s.median_abs_rel = 0.5 * (s.median_abs_rel + *std::max_element(sorted.begin(), sorted.begin() + mid));
  s.abs_rel = std::move(abs_rel);
  return s;
}

}  // namespace

DepthReference MakeDepthReference(ColmapModel model, const std::vector<std::pair<std::string, Rigid3>>& views, const std::string& origin) {
  DepthReference r;
  for (const auto& [id, image] : model.images) r.image_of_name[image.name] = id;
  std::vector<Eigen::Vector3d> scene_centres, model_centres;
  for (const auto& [name, cam_from_world] : views) {
    const auto it = r.image_of_name.find(name);
    if (it == r.image_of_name.end()) continue;
    const ColmapImage& image = model.images.at(it->second);
    scene_centres.push_back(cam_from_world.centre);
    model_centres.push_back(RigidFromColmap(image.qvec, image.tvec).centre);
  }
  r.shared_views = static_cast<int>(scene_centres.size());
  if (r.shared_views < 2)
    throw Error(Msg() << origin << ": holds " << r.shared_views << " of the scene's views by name; its depth scale needs 2 or more");
  // The spread of the centres about their means, in each frame: their ratio is the similarity's scale.
  // A spread within rounding of the centres' own size is none.
  auto spread = [](const std::vector<Eigen::Vector3d>& c) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    double size = 0;
    for (const auto& x : c) mean += x / c.size(), size = std::max(size, x.norm());
    double sum = 0;
    for (const auto& x : c) sum += (x - mean).squaredNorm();
    return std::sqrt(sum) > 1e-9 * (1 + size) ? std::sqrt(sum) : 0.0;
  };
  const double scene_spread = spread(scene_centres), model_spread = spread(model_centres);
  if (!(model_spread > 0) || !(scene_spread > 0) || !std::isfinite(scene_spread / model_spread))
    throw Error(Msg() << origin << ": the camera centres of the views it shares with the scene coincide; no depth scale");
  r.scale = scene_spread / model_spread;
  r.model = std::move(model);
  r.origin = origin;
  return r;
}

DepthScore ScoreDepth(const DepthReference& reference, const std::string& view_name, const cv::Mat& depth) {
  SNV_CHECK(depth.type() == CV_32F);
  const auto it = reference.image_of_name.find(view_name);
  if (it == reference.image_of_name.end()) return {};
  const ColmapImage& image = reference.model.images.at(it->second);
  const ColmapCamera& camera = reference.model.cameras.at(image.camera_id);
  const Rigid3 cam_from_world = RigidFromColmap(image.qvec, image.tvec);
  // Observations are in the model camera's pixels (centres at +0.5); the depth map may be smaller.
  const double sx = static_cast<double>(depth.cols) / camera.width, sy = static_cast<double>(depth.rows) / camera.height;
  std::vector<double> abs_rel;
  for (size_t k = 0; k < image.point3d_ids.size(); ++k) {
    const auto point = reference.model.points3d.find(image.point3d_ids[k]);
    if (point == reference.model.points3d.end()) continue;
    const double truth = reference.scale * (cam_from_world * point->second.xyz).z();
    const int x = static_cast<int>(std::floor(image.points2d[k].x() * sx)), y = static_cast<int>(std::floor(image.points2d[k].y() * sy));
    if (!(truth > 0) || x < 0 || y < 0 || x >= depth.cols || y >= depth.rows) continue;
    const double rendered = depth.at<float>(y, x);
    if (!(rendered > 0) || !std::isfinite(rendered)) continue;
    abs_rel.push_back(std::abs(rendered - truth) / truth);
  }
  return Summarise(std::move(abs_rel));
}

DepthScore PoolDepthScores(const std::vector<DepthScore>& scores) {
  std::vector<double> all;
  for (const DepthScore& s : scores) all.insert(all.end(), s.abs_rel.begin(), s.abs_rel.end());
  return Summarise(std::move(all));
}

}  // namespace sparsenvs
