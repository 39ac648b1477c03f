#pragma once
// The workspace folder: the only code that knows where artifacts live (DESIGN §3), and the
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

class Workspace {
 public:
  // Does not touch the disk: a stage creates folders only when it writes its outputs.
  explicit Workspace(std::filesystem::path root);

  const std::filesystem::path& root() const { return root_; }
  std::filesystem::path ManifestPath() const { return root_ / "manifest.json"; }
  std::filesystem::path ImagesDir() const { return root_ / "images"; }
  std::filesystem::path ImagePath(const std::string& name) const { return ImagesDir() / name; }
  std::filesystem::path ColmapDir() const { return root_ / "colmap"; }
  std::filesystem::path ColmapDatabasePath() const { return ColmapDir() / "database.db"; }
  std::filesystem::path SparseDir() const { return ColmapDir() / "sparse" / "0"; }
  std::filesystem::path ColmapLogPath(const std::string& step) const { return ColmapDir() / "logs" / (step + ".log"); }
  std::filesystem::path SceneDir() const { return root_ / "scene"; }
  std::filesystem::path CamerasPath() const { return SceneDir() / "cameras.json"; }
  std::filesystem::path PosesBoundsPath() const { return SceneDir() / "poses_bounds.npy"; }
  std::filesystem::path NormalizationPath() const { return SceneDir() / "normalization.json"; }
  std::filesystem::path ViewsPath() const { return SceneDir() / "views.json"; }
  std::filesystem::path ModelDir() const { return root_ / "model"; }
  std::filesystem::path RendersDir() const { return root_ / "renders"; }
  std::filesystem::path MetricsDir() const { return root_ / "metrics"; }
  std::filesystem::path ExportDir(const std::string& format) const { return root_ / "export" / format; }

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
