#include "pipeline/train/train_log.h"

#include <algorithm>
#include <cstdio>
#include <sstream>

#include "io/atomic_file.h"
#include "pipeline/common/plot.h"

namespace sparsenvs {
namespace fs = std::filesystem;

std::vector<LogRow> ReadLog(const fs::path& path) {
  std::vector<LogRow> rows;
  if (!fs::exists(path)) return rows;
  std::istringstream in(ReadFile(path));
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    LogRow r{};
    if (std::sscanf(line.c_str(), "%d,%lf,%lf,%lf,%lf", &r.step, &r.loss, &r.psnr, &r.lr, &r.seconds) == 5) rows.push_back(r);
  }
  return rows;
}

void WriteLog(const fs::path& path, const std::vector<LogRow>& rows) {
  std::ostringstream out;
  out << "step,loss,psnr,lr,seconds\n";
  for (const LogRow& r : rows) {
    char line[160];
    std::snprintf(line, sizeof(line), "%d,%.6f,%.4f,%.6g,%.1f\n", r.step, r.loss, r.psnr, r.lr, r.seconds);
    out << line;
  }
  WriteFileAtomic(path, out.str());
}

void PlotLog(const fs::path& path, const std::vector<LogRow>& rows, const std::vector<ValidationRow>& validation) {
  PlotSeries train{"train PSNR (batch)", {}, {}}, smooth{"train PSNR (avg of 20 logs)", {}, {}};
  double window = 0;
  for (size_t i = 0; i < rows.size(); ++i) {
    train.x.push_back(rows[i].step);
    train.y.push_back(rows[i].psnr);
    window += rows[i].psnr - (i >= 20 ? rows[i - 20].psnr : 0);
    smooth.x.push_back(rows[i].step);
    smooth.y.push_back(window / std::min<size_t>(i + 1, 20));
  }
  std::vector<PlotSeries> series = {train, smooth};
  for (const ValidationRow& r : validation) {
    auto it = std::find_if(series.begin(), series.end(), [&](const PlotSeries& s) { return s.label == "validation " + r.scene; });
    if (it == series.end()) it = series.insert(series.end(), PlotSeries{"validation " + r.scene, {}, {}, true});
    it->x.push_back(r.step);
    it->y.push_back(r.psnr);
  }
  PlotToPng(path, "sparsenvs training", "step", "PSNR (dB)", series);
}

}  // namespace sparsenvs
