#include "pipeline/train/few_view_losses.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

namespace sparsenvs {

torch::Tensor DepthCoordinate(const torch::Tensor& depth, double near, double far, bool inverse_depth) {
  if (inverse_depth) return (1.0 / near - depth.clamp_min(1e-6 * near).reciprocal()) / (1.0 / near - 1.0 / far);
  return (depth - near) / (far - near);
}

torch::Tensor PointDepthError(const torch::Tensor& depth, const torch::Tensor& target, const torch::Tensor& weight, double near,
                              double far, bool inverse_depth, double delta) {
  const torch::Tensor e =
      (DepthCoordinate(depth.clamp(near, far), near, far, inverse_depth) - DepthCoordinate(target, near, far, inverse_depth)).abs();
  const torch::Tensor robust = torch::where(e < delta, 0.5 * e * e / delta, e - 0.5 * delta);
  return weight * robust;
}

torch::Tensor PointMassError(const torch::Tensor& weights, const torch::Tensor& z, const torch::Tensor& target, const torch::Tensor& weight,
                             double near, double far, bool inverse_depth, double width) {
  const torch::Tensor s = DepthCoordinate(z.clamp(near, far), near, far, inverse_depth);
  const torch::Tensor at = DepthCoordinate(target, near, far, inverse_depth).unsqueeze(1);
  const torch::Tensor near_point = (weights * torch::exp(-0.5 * ((s - at) / width).pow(2))).sum(1);
  return weight * (1 - near_point);
}

torch::Tensor PatchRoughness(const torch::Tensor& values, int side) {
  const torch::Tensor v = values.reshape({-1, side, side});
  const torch::Tensor across = (v.slice(2, 1) - v.slice(2, 0, side - 1)).pow(2).flatten(1);
  const torch::Tensor down = (v.slice(1, 1) - v.slice(1, 0, side - 1)).pow(2).flatten(1);
  return torch::cat({across, down}, 1).mean(1);
}

torch::Tensor PatchPixels(int width, int height, int count, int side, at::Generator& generator) {
  const torch::Tensor x0 = torch::randint(width - side + 1, {count, 1, 1}, generator, torch::kLong);
  const torch::Tensor y0 = torch::randint(height - side + 1, {count, 1, 1}, generator, torch::kLong);
  const torch::Tensor step = torch::arange(side, torch::kLong);
  const torch::Tensor x = (x0 + step.view({1, 1, side})).expand({count, side, side});
  const torch::Tensor y = (y0 + step.view({1, side, 1})).expand({count, side, side});
  return torch::stack({x.flatten(), y.flatten()}, 1).to(torch::kFloat32) + 0.5;
}

Rigid3 PoseBetween(const Rigid3& a, const Rigid3& b, double t) {
  const Eigen::Quaterniond qa(a.rotation), qb(b.rotation);
  Rigid3 p;
  p.rotation = qa.slerp(t, qb).normalized().toRotationMatrix();
  p.centre = (1 - t) * a.centre + t * b.centre;
  return p;
}

std::vector<int> ViewsNearestPose(const TrainingScene& scene, const Rigid3& pose, int count) {
  std::vector<std::pair<double, int>> scored;
  for (size_t i = 0; i < scene.views.size(); ++i) {
    const Rigid3& v = scene.views[i].cam_from_world;
    const double score = scene.kind == SceneKind::kForwardFacing
                             ? (v.centre - pose.centre).norm()
                             : std::acos(std::clamp(v.ViewDirection().dot(pose.ViewDirection()), -1.0, 1.0));
    scored.emplace_back(score, static_cast<int>(i));
  }
  std::sort(scored.begin(), scored.end());
  std::vector<int> out;
  for (int k = 0; k < std::min<int>(count, static_cast<int>(scored.size())); ++k) out.push_back(scored[k].second);
  return out;
}

}  // namespace sparsenvs
