#pragma once
// The eval stage's report: metrics/report.html (truth | render | error | depth per view, the
// summary table, the camera path, the fine-tune curve and the bench plot when they are there),
// and the error maps it shows.
#include <opencv2/core.hpp>
#include <optional>
#include <array>
#include <string>
#include <vector>

namespace sparsenvs {

// One scored view, as the eval stage writes it to metrics.json, per_view.csv and the report.
struct ViewScore {
  std::string name, target, sources;  // sources: space-separated names
  double psnr = 0, ssim = 0;
  std::optional<double> lpips;
  double seconds = 0, rays_per_second = 0, samples_per_ray = 0;
  std::optional<double> near, far;  // the depth map's colour range, where the render recorded it
};

// The views' means, as metrics.json and the report's summary give them.
struct ScoreMeans {
  double psnr = 0, ssim = 0, seconds = 0, rays_per_second = 0;
  std::optional<double> lpips;  // where every view has one
};
ScoreMeans MeanScores(const std::vector<ViewScore>& views);

struct ReportInputs {
  std::string scene, weights;
  bool finetuned = false;
  int finetune_steps = 0;
  int width = 0, height = 0;
  double render_scale = 1;
  bool mirror_average = false;
  std::string video;             // "path.mp4", "path.gif" or empty, in renders/
  bool finetune_curve = false;   // metrics/finetune_curve.png is there
  // The finetune stage's held-out check (its record's "held_out_check": view, pixels, base_psnr,
  // finetuned_psnr) and its message; empty: none.
  std::vector<std::array<std::string, 4>> finetune_check;
  std::string finetune_message;
  bool bench_plot = false;       // bench/bench.png is there
  std::string generated_at;      // UTC
  std::vector<std::string> source_photos;  // the source views' images, relative to metrics/
  std::vector<std::string> outputs;        // every file under renders/ and export/, relative to metrics/
};

// |render - truth| averaged over the channels, times 4, through the inferno colour map (RGB float).
cv::Mat ErrorMap(const cv::Mat& render, const cv::Mat& truth);

// The report's HTML. `views` must not be empty; the summary is their mean.
std::string ReportHtml(const ReportInputs& inputs, const std::vector<ViewScore>& views);

std::string HtmlEscape(const std::string& text);

}  // namespace sparsenvs
