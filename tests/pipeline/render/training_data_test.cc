// Scenes as tensors: pixel samples, mirrored views and the sources a step draws.
#include "pipeline/render/training_data.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>

#include "pipeline/render/tensor_bridge.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

TEST(TrainingDataTest, SamplePixelsPicksThePixelCentresAndColoursOfTheFlatIndices) {
  TrainingView view;
  view.image = torch::randint(256, {3, 5, 7}, torch::kUInt8);
  const torch::Tensor pick = torch::tensor({0, 6, 7, 34, 20}, torch::kLong);
  const PixelSample s = SamplePixels(view, pick);
  EXPECT_TRUE(torch::equal(s.pixels, AllPixels(7, 5).index_select(0, pick)));
  EXPECT_TRUE(torch::equal(s.colours, ToFloatImage(view.image).permute({1, 2, 0}).reshape({-1, 3}).index_select(0, pick)));
  EXPECT_EQ(s.pixels[3][0].item<float>(), 6.5f);  // index 34 = row 4, column 6
  EXPECT_EQ(s.pixels[3][1].item<float>(), 4.5f);
}

TEST(TrainingDataTest, AMirroredViewSeesTheReflectedWorldAtTheFlippedPixel) {
  // Reference: a world point placed by unprojecting a pixel of the original camera, reflected in
  // x = 0 by hand, must project to the pixel flipped left to right in the mirrored camera, and the
  // mirrored image holds the original's pixel columns in reverse order.
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 4, 64, 48, 1, 7);
  const TrainingScene scene = LoadTrainingScene(dir / "scene", 64, true);
  TrainingView view = scene.views[2];
  view.camera.cx = 27.3;  // off centre, so that cx -> width - cx shows
  view.tensors = ToTensors(view.camera, view.cam_from_world);
  const TrainingView m = MirroredView(view);
  const int w = view.camera.width, h = view.camera.height;
  const torch::Tensor image = ViewImage(view);
  ASSERT_TRUE(m.image.defined());
  for (int c = 0; c < w; ++c) EXPECT_TRUE(torch::equal(m.image.select(2, w - 1 - c), image.select(2, c))) << c;
  EXPECT_NEAR(m.cam_from_world.rotation.determinant(), 1.0, 1e-12);
  std::mt19937 random(3);
  std::uniform_real_distribution<double> unit(0, 1);
  for (int i = 0; i < 50; ++i) {
    const Eigen::Vector2d pixel(unit(random) * w, unit(random) * h);
    const double depth = 0.5 + 5 * unit(random);
    const Eigen::Vector3d x = view.cam_from_world.rotation.transpose() * (depth * view.camera.Unproject(pixel)) + view.cam_from_world.centre;
    const Eigen::Vector3d reflected(-x.x(), x.y(), x.z());
    const Eigen::Vector3d in_mirror = m.cam_from_world * reflected;
    EXPECT_NEAR(in_mirror.z(), depth, 1e-9);
    const Eigen::Vector2d seen = m.camera.Project(in_mirror);
    EXPECT_NEAR(seen.x(), w - pixel.x(), 1e-9);
    EXPECT_NEAR(seen.y(), pixel.y(), 1e-9);
    // The training rays through the flipped pixel reach the reflected point at the same depth.
    const RayBatch rays = PixelRays(m.tensors, torch::tensor({{static_cast<float>(w - pixel.x()), static_cast<float>(pixel.y())}}), 1, 2);
    const torch::Tensor at = rays.origins[0] + depth * rays.directions[0];
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(at[k].item<double>(), reflected[k], 2e-4 * (1 + std::abs(reflected[k])));
  }
  // Reflecting twice gives the view back.
  const TrainingView twice = MirroredView(m);
  EXPECT_TRUE(torch::equal(twice.image, image));
  EXPECT_NEAR(twice.camera.cx, view.camera.cx, 1e-12);
  EXPECT_TRUE(twice.cam_from_world.rotation == view.cam_from_world.rotation);
  EXPECT_TRUE(twice.cam_from_world.centre == view.cam_from_world.centre);
}

// `n` forward-facing views with their centres on the x axis, one unit apart.
TrainingScene ViewsOnALine(int n) {
  TrainingScene scene;
  for (int i = 0; i < n; ++i) {
    TrainingView v;
    v.cam_from_world.centre = Eigen::Vector3d(i, 0, 0);
    scene.views.push_back(v);
  }
  return scene;
}

TEST(TrainingDataTest, SourcesComeFromTheTwoVNearestOrAWiderPoolWhenAsked) {
  // Thirty forward-facing views on a line, one unit apart: the k·V nearest to view 15 are the
  // views within k·V/2 units of it, so the pool a draw came from shows in its farthest source.
  const TrainingScene scene = ViewsOnALine(30);
  const int target = 15, count = 3;
  auto farthest = [&](const std::vector<int>& sources) {
    int d = 0;
    for (int s : sources) {
      EXPECT_NE(s, target);
      d = std::max(d, std::abs(s - target));
    }
    return d;
  };
  // pool_factor_max 2 reproduces the draw made before the option: the 6 nearest, a permutation.
  at::Generator a = at::detail::createCPUGenerator(7), b = at::detail::createCPUGenerator(7);
  for (int step = 0; step < 50; ++step) {
    const std::vector<int> drawn = DrawSources(scene, target, count, 2, a);
    const std::vector<int> nearest = {14, 16, 13, 17, 12, 18};  // by distance, ties to the lower index
    const torch::Tensor order = torch::randperm(6, b, torch::kLong);
    for (int i = 0; i < count; ++i) EXPECT_EQ(drawn[i], nearest[order[i].item<int64_t>()]);
  }
  // pool_factor_max 4: pools of 6, 9 and 12 views, so sources up to 6 units away, and the wider
  // pools drawn about two times in three.
  std::map<int, int> widest;
  for (int step = 0; step < 600; ++step) {
    const std::vector<int> drawn = DrawSources(scene, target, count, 4, a);
    EXPECT_EQ(std::set<int>(drawn.begin(), drawn.end()).size(), static_cast<size_t>(count));
    ++widest[farthest(drawn)];
  }
  EXPECT_LE(widest.rbegin()->first, 6);
  int beyond = 0;
  for (const auto& [d, n] : widest) beyond += d > 3 ? n : 0;
  // A source lies beyond the 6 nearest with probability 1 - C(6,3)/C(9,3) from a pool of 9 and
  // 1 - C(6,3)/C(12,3) from one of 12, each pool a third of the steps: (0.762 + 0.909) / 3 = 0.557.
  EXPECT_NEAR(beyond / 600.0, 0.557, 0.07);
  // Fewer views than the pool: every other view is a candidate.
  TrainingScene small;
  small.views.assign(scene.views.begin(), scene.views.begin() + 4);
  const std::vector<int> all = DrawSources(small, 0, 3, 4, a);
  EXPECT_EQ(std::set<int>(all.begin(), all.end()), (std::set<int>{1, 2, 3}));
}

TEST(TrainingDataTest, SpreadSourcesSpanTheCaptureAndRepeatWithTheSeed) {
  // Thirty views on a line, one unit apart, the target in the middle. The first source is drawn
  // from the shuffled views and the others from the first half of them (15 of the other 29 views):
  // 15 distinct positions span at least 14 units, so the view farthest from the first source is at
  // least 7 units from it. The 2·V nearest views that DrawSources takes span at most 6.
  const TrainingScene scene = ViewsOnALine(30);
  const int target = 15;
  at::Generator a = at::detail::createCPUGenerator(3), b = at::detail::createCPUGenerator(3);
  double mean_span = 0;
  for (int step = 0; step < 400; ++step) {
    const int count = 2 + step % 2;
    const std::vector<int> sources = SpreadSources(scene, target, count, a);
    ASSERT_EQ(sources.size(), static_cast<size_t>(count));
    EXPECT_EQ(std::set<int>(sources.begin(), sources.end()).size(), sources.size());
    EXPECT_EQ(std::count(sources.begin(), sources.end(), target), 0);
    const auto [lo, hi] = std::minmax_element(sources.begin(), sources.end());
    EXPECT_GE(*hi - *lo, 7);
    mean_span += (*hi - *lo) / 400.0;
    EXPECT_EQ(SpreadSources(scene, target, count, b), sources);  // the same draw from the same generator state
  }
  // Sources spread over the line: on average more than two thirds of its 29 units.
  EXPECT_GT(mean_span, 20);
  // A target near one end has the sources beside it on some steps, between them on others.
  int beside = 0;
  for (int step = 0; step < 200; ++step) {
    const std::vector<int> sources = SpreadSources(scene, 1, 3, a);
    beside += *std::min_element(sources.begin(), sources.end()) > 1;
  }
  EXPECT_GT(beside, 20);
  EXPECT_LT(beside, 180);
  // Fewer views than sources asked: every other view.
  TrainingScene small;
  small.views.assign(scene.views.begin(), scene.views.begin() + 3);
  const std::vector<int> all = SpreadSources(small, 1, 3, a);
  EXPECT_EQ(std::set<int>(all.begin(), all.end()), (std::set<int>{0, 2}));
}

}  // namespace
}  // namespace sparsenvs
