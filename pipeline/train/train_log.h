#pragma once
// A training run's log (train_log.csv: step,loss,psnr,lr,seconds), its validation rows and the
// training curve drawn from both.
#include <filesystem>
#include <string>
#include <vector>

namespace sparsenvs {

struct LogRow {
  int step;
  double loss, psnr, lr, seconds;
};

struct ValidationRow {
  int step;
  std::string scene;
  double psnr;
};

// The rows of a log file; none when it is missing. Malformed lines are skipped.
std::vector<LogRow> ReadLog(const std::filesystem::path& path);
void WriteLog(const std::filesystem::path& path, const std::vector<LogRow>& rows);  // atomic
// training_curve.png: the batch PSNR, its mean over 20 log rows, and each validation scene's PSNR.
void PlotLog(const std::filesystem::path& path, const std::vector<LogRow>& rows, const std::vector<ValidationRow>& validation);

}  // namespace sparsenvs
