// The training-curve plot: round ticks, and no point hidden by the frame or the legend.
#include "pipeline/common/plot.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgcodecs.hpp>

#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

TEST(PlotTest, TicksAreRoundStepsInsideTheRange) {
  // Worked by hand: 10..16000 over about 6 ticks is 2665 a tick, nearest to 2000 of 1000 / 2000 /
  // 5000 on a log scale; 13.47..32.18 is 3.12, nearer 2 than 5; -0.05..1.05 is 0.18, nearest 0.2.
  auto near = [](const std::vector<double>& got, const std::vector<double>& want) {
    ASSERT_EQ(got.size(), want.size());
    for (size_t i = 0; i < got.size(); ++i) EXPECT_NEAR(got[i], want[i], 1e-9 * std::max(1.0, std::abs(want[i])));
  };
  near(NiceTicks(10, 16000), {2000, 4000, 6000, 8000, 10000, 12000, 14000, 16000});
  near(NiceTicks(13.47, 32.18), {14, 16, 18, 20, 22, 24, 26, 28, 30, 32});
  near(NiceTicks(-0.05, 1.05), {0, 0.2, 0.4, 0.6, 0.8, 1.0});
  EXPECT_FALSE(std::signbit(NiceTicks(-0.05, 1.05)[0]));  // a tick at zero prints as 0, not -0
  EXPECT_TRUE(NiceTicks(1, 1).empty());
  EXPECT_TRUE(NiceTicks(0, INFINITY).empty());
}

TEST(PlotTest, NoPointIsDrawnOnTheFrameOrUnderTheLegend) {
  // Points at the data's extremes, two of them under the legend's usual top-right place, none at
  // the top left; the axes have 5 % margins, the plot area spans x 70..780 and y 40..450 of the
  // 800 x 500 canvas.
  testing::TempDir dir;
  PlotSeries points{"a label long enough to make a wide legend box", {0, 10, 10, 9}, {0, 0.5, 1, 0.97}, true};
  PlotToPng(dir / "p.png", "t", "x", "y", {points});
  const cv::Mat png = cv::imread((dir / "p.png").string());
  ASSERT_EQ(png.cols, 800);
  ASSERT_EQ(png.rows, 500);
  for (size_t i = 0; i < points.x.size(); ++i) {
    const double fx = (points.x[i] + 0.5) / 11.0, fy = (points.y[i] + 0.05) / 1.1;
    const int col = 70 + static_cast<int>(fx * 710), row = 450 - static_cast<int>(fy * 410);
    const cv::Vec3b colour = png.at<cv::Vec3b>(row, col);
    EXPECT_EQ(colour, cv::Vec3b(180, 119, 31)) << "point " << i << " at (" << col << ", " << row << ") is hidden or off the data";
    EXPECT_GT(col, 74) << "point " << i << " on the frame";
    EXPECT_LT(col, 776) << "point " << i << " on the frame";
  }
}

TEST(PlotTest, WhereEveryCornerHidesAMarkerTheLegendGetsABandAboveTheData) {
  // A training curve's case: a line zig-zagging between 0 and 1 over the whole x range, and markers
  // (validation) in all four corners of the data, each under the legend's box in that corner
  // without headroom. Every marker's colour (the second series') must show in its column, in its
  // half of the plot: the columns follow from x alone (the x axis does not move), the rows do not.
  testing::TempDir dir;
  PlotSeries line{"a batch line with a label long enough to make a wide legend box", {}, {}};
  for (int i = 0; i <= 100; ++i) line.x.push_back(i), line.y.push_back(i % 2);
  const PlotSeries markers{"markers", {0, 100, 0, 100}, {1, 1, 0, 0}, true};
  PlotToPng(dir / "p.png", "t", "x", "y", {line, markers});
  const cv::Mat png = cv::imread((dir / "p.png").string());
  ASSERT_EQ(png.rows, 500);
  for (size_t i = 0; i < markers.x.size(); ++i) {
    const int col = 70 + static_cast<int>((markers.x[i] + 5) / 110.0 * 710);
    const bool upper = markers.y[i] > 0.5;
    int found = 0;
    for (int row = upper ? 40 : 245; row < (upper ? 245 : 450); ++row) found += png.at<cv::Vec3b>(row, col) == cv::Vec3b(14, 127, 255);
    EXPECT_GT(found, 0) << "marker " << i << " (column " << col << ") is hidden";
  }
}

}  // namespace
}  // namespace sparsenvs
