#pragma once
// The workspace folder: the only code that knows where artifacts live (docs/design.md §3), and the
// manifest that records, per stage, what ran with which inputs and what it produced.
#include <filesystem>
#include <map>
#include <optional>
#include <nlohmann/json.hpp>
#include <string>

namespace sparsenvs {

struct StageRecord {
  std::string status;                          // "done" or "failed"
  nlohmann::json params = nlohmann::json::object();
  std::map<std::string, std::string> inputs;   // input path (as given) -> digest
  std::map<std::string, std::string> outputs;  // workspace-relative path -> digest
  double seconds = 0;
  std::map<std::string, std::string> versions; // tool -> version
  std::string finished_at;                     // UTC, ISO 8601
  std::string message;                         // notices worth keeping (fallbacks, guesses)
};

// What lives inside the stage folders. A stage writes its folder staged beside the real one and
// swaps it in whole, so these take the folder (real or staged) rather than the workspace.
namespace colmap_layout {
inline std::filesystem::path Database(const std::filesystem::path& colmap) { return colmap / "database.db"; }
inline std::filesystem::path Sparse(const std::filesystem::path& colmap) { return colmap / "sparse" / "0"; }
inline std::filesystem::path Registered(const std::filesystem::path& colmap) { return colmap / "sparse" / "registered"; }
inline std::filesystem::path RegisterList(const std::filesystem::path& colmap) { return colmap / "register_list.txt"; }
inline std::filesystem::path Log(const std::filesystem::path& colmap, const std::string& step) { return colmap / "logs" / (step + ".log"); }
}  // namespace colmap_layout

namespace finetune_layout {
inline std::filesystem::path Latest(const std::filesystem::path& finetune) { return finetune / "latest.ckpt"; }
inline std::filesystem::path Settings(const std::filesystem::path& finetune) { return finetune / "settings.json"; }
inline std::filesystem::path Curve(const std::filesystem::path& finetune) { return finetune / "training_curve.png"; }
}  // namespace finetune_layout

namespace splats_layout {
inline std::filesystem::path Latest(const std::filesystem::path& splats) { return splats / "latest.ckpt"; }
inline std::filesystem::path Seed(const std::filesystem::path& splats) { return splats / "seed.ckpt"; }  // the views fitted to
inline std::filesystem::path Settings(const std::filesystem::path& splats) { return splats / "settings.json"; }
inline std::filesystem::path Log(const std::filesystem::path& splats) { return splats / "train_log.csv"; }
inline std::filesystem::path Curve(const std::filesystem::path& splats) { return splats / "training_curve.png"; }
inline std::filesystem::path Viewer(const std::filesystem::path& splats) { return splats / "viewer.html"; }
}  // namespace splats_layout

namespace renders_layout {
inline std::filesystem::path Views(const std::filesystem::path& renders) { return renders / "views"; }
inline std::filesystem::path Still(const std::filesystem::path& renders, const std::string& stem) { return Views(renders) / (stem + ".png"); }
inline std::filesystem::path Depth(const std::filesystem::path& renders, const std::string& stem) { return Views(renders) / (stem + "_depth.png"); }
inline std::filesystem::path Frames(const std::filesystem::path& renders) { return renders / "path"; }
inline std::filesystem::path Frame(const std::filesystem::path& renders, const std::string& name) { return Frames(renders) / name; }
inline std::filesystem::path Video(const std::filesystem::path& renders, const std::string& name) { return renders / name; }  // path.mp4, path.gif
inline std::filesystem::path FfmpegLog(const std::filesystem::path& renders) { return renders / "ffmpeg.log"; }
inline std::filesystem::path Stills(const std::filesystem::path& renders) { return renders / "stills.json"; }
inline std::filesystem::path PathJson(const std::filesystem::path& renders) { return renders / "path.json"; }  // nerfstudio camera path
// `render --cameras FILE --name NAME`: renders/NAME/{NNNN.png, NNNN_depth.png, cameras.json, NAME.mp4}.
inline std::filesystem::path Cameras(const std::filesystem::path& renders, const std::string& name) { return renders / name; }
}  // namespace renders_layout

namespace metrics_layout {
inline std::filesystem::path Views(const std::filesystem::path& metrics) { return metrics / "views"; }
inline std::filesystem::path Truth(const std::filesystem::path& metrics, const std::string& stem) { return Views(metrics) / (stem + "_truth.png"); }
inline std::filesystem::path ErrorMap(const std::filesystem::path& metrics, const std::string& stem) { return Views(metrics) / (stem + "_error.png"); }
inline std::filesystem::path Json(const std::filesystem::path& metrics) { return metrics / "metrics.json"; }
inline std::filesystem::path PerView(const std::filesystem::path& metrics) { return metrics / "per_view.csv"; }
inline std::filesystem::path Report(const std::filesystem::path& metrics) { return metrics / "report.html"; }
inline std::filesystem::path FinetuneCurve(const std::filesystem::path& metrics) { return metrics / "finetune_curve.png"; }
}  // namespace metrics_layout

class Workspace {
 public:
  // Does not touch the disk: a stage creates folders only when it writes its outputs.
  explicit Workspace(std::filesystem::path root);

  const std::filesystem::path& root() const { return root_; }
  std::filesystem::path ManifestPath() const { return root_ / "manifest.json"; }
  std::filesystem::path ImagesDir() const { return root_ / "images"; }
  std::filesystem::path ImagePath(const std::string& name) const { return ImagesDir() / name; }
  std::filesystem::path ColmapDir() const { return root_ / "colmap"; }
  std::filesystem::path ColmapDatabasePath() const { return colmap_layout::Database(ColmapDir()); }
  std::filesystem::path SparseDir() const { return colmap_layout::Sparse(ColmapDir()); }
  std::filesystem::path ColmapLogPath(const std::string& step) const { return colmap_layout::Log(ColmapDir(), step); }
  // Where a failed sfm run's folder goes when an earlier model stays in colmap/.
  std::filesystem::path FailedColmapDir() const { return root_ / "colmap.failed"; }
  std::filesystem::path SceneDir() const { return root_ / "scene"; }
  std::filesystem::path CamerasPath() const { return SceneDir() / "cameras.json"; }
  std::filesystem::path PosesBoundsPath() const { return SceneDir() / "poses_bounds.npy"; }
  std::filesystem::path NormalizationPath() const { return SceneDir() / "normalization.json"; }
  std::filesystem::path ViewsPath() const { return SceneDir() / "views.json"; }
  std::filesystem::path ModelDir() const { return root_ / "model"; }
  std::filesystem::path FeaturesPath() const { return ModelDir() / "features.ckpt"; }
  std::filesystem::path FinetuneDir() const { return ModelDir() / "finetune"; }
  std::filesystem::path FinetunedWeightsPath() const { return finetune_layout::Latest(FinetuneDir()); }
  std::filesystem::path SplatsDir() const { return ModelDir() / "splats"; }
  std::filesystem::path SplatsPath() const { return splats_layout::Latest(SplatsDir()); }
  std::filesystem::path RendersDir() const { return root_ / "renders"; }
  std::filesystem::path StillsPath() const { return renders_layout::Stills(RendersDir()); }
  std::filesystem::path MetricsDir() const { return root_ / "metrics"; }
  std::filesystem::path ReportPath() const { return metrics_layout::Report(MetricsDir()); }
  // A `bench --out <ws>/bench` plot, which the report shows when it is there.
  std::filesystem::path BenchPlotPath() const { return root_ / "bench" / "bench.png"; }
  std::filesystem::path ExportsDir() const { return root_ / "export"; }
  std::filesystem::path ExportDir(const std::string& format) const { return ExportsDir() / format; }

  bool HasScene() const;
  // Throws sparsenvs::Error saying which command creates the scene when there is none.
  void RequireScene() const;

  // The manifest; an absent file reads as empty. A malformed one is an error naming the file.
  nlohmann::json ReadManifest() const;
  std::optional<StageRecord> ReadStage(const std::string& stage) const;
  // Read-modify-write of the manifest, atomically; other stages' records are kept.
  void WriteStage(const std::string& stage, const StageRecord& record) const;
  // The workspace-relative form of a path inside it.
  std::string Relative(const std::filesystem::path& path) const;

 private:
  std::filesystem::path root_;
};

std::string UtcNow();

}  // namespace sparsenvs
