#pragma once
// Small line and scatter plots drawn with OpenCV, for training curves and speed-vs-error charts.
#include <filesystem>
#include <string>
#include <vector>

namespace sparsenvs {

struct PlotSeries {
  std::string label;
  std::vector<double> x, y;
  bool points_only = false;  // scatter instead of a line
};

// Round tick positions in [lo, hi]: multiples of 1, 2 or 5 times a power of ten, the step nearest to
// (hi - lo) / about. Empty when the range is empty or not finite.
std::vector<double> NiceTicks(double lo, double hi, int about = 6);

// Writes a PNG (atomically). Axes span the data with 5 % margins; NaN/Inf values are skipped.
void PlotToPng(const std::filesystem::path& path, const std::string& title, const std::string& x_label, const std::string& y_label,
               const std::vector<PlotSeries>& series, int width = 800, int height = 500);

}  // namespace sparsenvs
