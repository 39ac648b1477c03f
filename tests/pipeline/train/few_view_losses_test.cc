// The few-view fine-tune's terms against values worked out by hand and finite differences in fp64,
// and the poses and patches they are evaluated on against known geometry.
#include "pipeline/train/few_view_losses.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <set>

namespace sparsenvs {
namespace {

TEST(FewViewLossesTest, DepthCoordinateRunsFromNearToFarLinearInTheSamplingSpace) {
  const double near = 2, far = 8;
  const torch::Tensor z = torch::tensor({2.0, 8.0, 5.0, 1.0 / (0.5 / 2 + 0.5 / 8)}, torch::kFloat64);
  const torch::Tensor linear = DepthCoordinate(z, near, far, false), inverse = DepthCoordinate(z, near, far, true);
  EXPECT_NEAR(linear[0].item<double>(), 0, 1e-12);
  EXPECT_NEAR(linear[1].item<double>(), 1, 1e-12);
  EXPECT_NEAR(linear[2].item<double>(), 0.5, 1e-12);  // the midpoint in depth
  EXPECT_NEAR(inverse[0].item<double>(), 0, 1e-12);
  EXPECT_NEAR(inverse[1].item<double>(), 1, 1e-12);
  EXPECT_NEAR(inverse[3].item<double>(), 0.5, 1e-12);  // the midpoint in inverse depth: the harmonic mean
}

TEST(FewViewLossesTest, PointDepthErrorIsQuadraticNearTheTargetLinearFarFromItAndWeighted) {
  const double near = 1, far = 11, delta = 0.02;  // linear coordinate: a depth error e is e / 10
  const torch::Tensor target = torch::full({4}, 6.0, torch::kFloat64);
  const torch::Tensor depth = torch::tensor({6.0, 6.1, 7.0, 7.0}, torch::kFloat64);
  const torch::Tensor weight = torch::tensor({1.0, 1.0, 0.5, 0.0}, torch::kFloat64);
  const torch::Tensor e = PointDepthError(depth, target, weight, near, far, false, delta);
  EXPECT_NEAR(e[0].item<double>(), 0, 1e-15);
  EXPECT_NEAR(e[1].item<double>(), 0.5 * 0.01 * 0.01 / delta, 1e-12);  // |e| = 0.01 < delta
  EXPECT_NEAR(e[2].item<double>(), 0.5 * (0.1 - 0.5 * delta), 1e-12);  // |e| = 0.1 > delta, weight 0.5
  EXPECT_EQ(e[3].item<double>(), 0);                                  // weight 0: nothing
  // Its gradient against central differences, in both spaces, on either side of delta.
  for (bool inverse : {false, true})
    for (double d : {5.5, 5.97, 6.02, 9.0}) {
      torch::Tensor x = torch::tensor({d}, torch::dtype(torch::kFloat64).requires_grad(true));
      PointDepthError(x, target.slice(0, 0, 1), weight.slice(0, 0, 1), near, far, inverse, delta).sum().backward();
      const double h = 1e-6;
      auto f = [&](double v) {
        return PointDepthError(torch::tensor({v}, torch::kFloat64), target.slice(0, 0, 1), weight.slice(0, 0, 1), near, far, inverse, delta)
            .item<double>();
      };
      EXPECT_NEAR(x.grad().item<double>(), (f(d + h) - f(d - h)) / (2 * h), 1e-6) << d << (inverse ? " inverse" : " linear");
    }
}

// A ray with (almost) no opacity renders an expected depth near 0: the error stays that of a depth
// at near, not the inverse of ~0.
TEST(FewViewLossesTest, PointDepthErrorOfARayWithoutOpacityIsBounded) {
  const torch::Tensor e = PointDepthError(torch::tensor({1e-12}, torch::kFloat64), torch::tensor({8.0}, torch::kFloat64),
                                          torch::ones({1}, torch::kFloat64), 2, 8, true, 0.02);
  EXPECT_NEAR(e.item<double>(), 1 - 0.01, 1e-9);  // coordinate 0 against 1
}

TEST(FewViewLossesTest, PointMassErrorIsTheShareOfWeightAwayFromThePoint) {
  const double near = 1, far = 11;  // linear coordinate: depth 6 is 0.5
  const torch::Tensor z = torch::tensor({{2.0, 6.0, 10.0}}, torch::kFloat64).repeat({4, 1});
  const torch::Tensor w = torch::tensor({{0.0, 1.0, 0.0}, {0.0, 0.0, 0.0}, {0.5, 0.5, 0.0}, {0.0, 0.0, 1.0}}, torch::kFloat64);
  const torch::Tensor target = torch::full({4}, 6.0, torch::kFloat64), weight = torch::tensor({1.0, 1.0, 1.0, 0.5}, torch::kFloat64);
  const torch::Tensor e = PointMassError(w, z, target, weight, near, far, false, 0.02);
  EXPECT_NEAR(e[0].item<double>(), 0, 1e-12);    // all of it at the point
  EXPECT_NEAR(e[1].item<double>(), 1, 1e-12);    // none on the ray
  EXPECT_NEAR(e[2].item<double>(), 0.5, 1e-12);  // half of it 0.4 (20 widths) away
  EXPECT_NEAR(e[3].item<double>(), 0.5, 1e-12);  // all of it away, confidence 0.5
  // Its gradient with respect to the weights and the point's depth against central differences.
  const double width = 0.1, h = 1e-6;
  const torch::Tensor w0 = torch::tensor({{0.2, 0.3, 0.1}}, torch::kFloat64), t0 = torch::tensor({5.3}, torch::kFloat64);
  const torch::Tensor one = torch::ones({1}, torch::kFloat64), z0 = z.slice(0, 0, 1);
  auto f = [&](const torch::Tensor& wv, const torch::Tensor& tv) {
    return PointMassError(wv, z0, tv, one, near, far, false, width).item<double>();
  };
  torch::Tensor wg = w0.clone().requires_grad_(true);
  PointMassError(wg, z0, t0, one, near, far, false, width).sum().backward();
  for (int n = 0; n < 3; ++n) {
    torch::Tensor up = w0.clone(), down = w0.clone();
    up[0][n] += h, down[0][n] -= h;
    EXPECT_NEAR(wg.grad()[0][n].item<double>(), (f(up, t0) - f(down, t0)) / (2 * h), 1e-6) << n;
  }
}

TEST(FewViewLossesTest, PatchRoughnessIsZeroOnAConstantAndHalfTheSquaredSlopeOnARamp) {
  const int side = 4;
  EXPECT_NEAR(PatchRoughness(torch::full({2 * side * side}, 0.3, torch::kFloat64), side).abs().max().item<double>(), 0, 1e-15);
  // Patch 0 rises by 0.1 per column (the 12 pairs across differ by 0.1, the 12 down by 0); patch 1
  // by 0.2 per row.
  torch::Tensor v = torch::zeros({2, side, side}, torch::kFloat64);
  for (int r = 0; r < side; ++r)
    for (int c = 0; c < side; ++c) v[0][r][c] = 0.1 * c, v[1][r][c] = 0.2 * r;
  const torch::Tensor rough = PatchRoughness(v.flatten(), side);
  EXPECT_NEAR(rough[0].item<double>(), 0.01 / 2, 1e-12);
  EXPECT_NEAR(rough[1].item<double>(), 0.04 / 2, 1e-12);
}

TEST(FewViewLossesTest, PatchPixelsAreWholeSquaresInsideTheImageRowsInOrder) {
  at::Generator g = at::detail::createCPUGenerator(3);
  const int width = 9, height = 6, side = 4, count = 50;
  const torch::Tensor p = PatchPixels(width, height, count, side, g);
  ASSERT_EQ(p.size(0), count * side * side);
  std::set<std::pair<int, int>> corners;
  for (int k = 0; k < count; ++k) {
    const double x0 = p[k * side * side][0].item<double>(), y0 = p[k * side * side][1].item<double>();
    EXPECT_GE(x0, 0.5);
    EXPECT_GE(y0, 0.5);
    EXPECT_LE(x0 + side - 1, width - 0.5);
    EXPECT_LE(y0 + side - 1, height - 0.5);
    corners.insert({static_cast<int>(x0), static_cast<int>(y0)});
    for (int r = 0; r < side; ++r)
      for (int c = 0; c < side; ++c) {
        EXPECT_EQ(p[k * side * side + r * side + c][0].item<double>(), x0 + c);
        EXPECT_EQ(p[k * side * side + r * side + c][1].item<double>(), y0 + r);
      }
  }
  EXPECT_GT(corners.size(), 10u);  // positions are drawn, not fixed
}

TEST(FewViewLossesTest, PoseBetweenInterpolatesCentreAndRotationAndGoesOnPastTheEnds) {
  Rigid3 a, b;
  a.centre = {0, 0, 0};
  b.centre = {2, 0, 0};
  a.rotation = Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitY()).toRotationMatrix();
  b.rotation = Eigen::AngleAxisd(0.6, Eigen::Vector3d::UnitY()).toRotationMatrix();
  for (double t : {-0.2, 0.0, 0.25, 1.0, 1.2}) {
    const Rigid3 p = PoseBetween(a, b, t);
    EXPECT_NEAR((p.centre - Eigen::Vector3d(2 * t, 0, 0)).norm(), 0, 1e-12) << t;
    const Eigen::Matrix3d expected = Eigen::AngleAxisd(0.2 + 0.4 * t, Eigen::Vector3d::UnitY()).toRotationMatrix();
    EXPECT_NEAR((p.rotation - expected).norm(), 0, 1e-12) << t;
    EXPECT_LT(p.OrthonormalityError(), 1e-12);
  }
}

TEST(FewViewLossesTest, ViewsNearestPoseRankByCentreForForwardScenesAndByAngleForObjects) {
  TrainingScene scene;
  for (double x : {0.0, 1.0, 3.0}) {
    TrainingView v;
    v.cam_from_world.centre = {x, 0, 0};
    v.cam_from_world.rotation = Eigen::AngleAxisd(-0.3 * x, Eigen::Vector3d::UnitY()).toRotationMatrix();
    scene.views.push_back(v);
  }
  Rigid3 pose;
  pose.centre = {2.1, 0, 0};  // nearest centres: 3, then 1, then 0
  pose.rotation = Eigen::AngleAxisd(-0.05, Eigen::Vector3d::UnitY()).toRotationMatrix();  // nearest directions: 0, 1, 3
  scene.kind = SceneKind::kForwardFacing;
  EXPECT_EQ(ViewsNearestPose(scene, pose, 2), (std::vector<int>{2, 1}));
  scene.kind = SceneKind::kObject;
  EXPECT_EQ(ViewsNearestPose(scene, pose, 3), (std::vector<int>{0, 1, 2}));
}

}  // namespace
}  // namespace sparsenvs
