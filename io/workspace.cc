#include "io/workspace.h"

#include <chrono>
#include <ctime>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/json_file.h"
#include "sparsenvs/version.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

Workspace::Workspace(fs::path root) : root_(std::move(root)) {}

bool Workspace::HasScene() const { return fs::is_regular_file(CamerasPath()); }

void Workspace::RequireScene() const {
  if (!HasScene())
    throw Error(Msg() << root_.string() << ": workspace has no scene yet (no scene/cameras.json); run `sparsenvs import-llff`, "
                      << "`import-blender`, `import-transforms` or `sfm` + `normalize` first");
}

json Workspace::ReadManifest() const {
  if (!fs::exists(ManifestPath())) return json::object();
  const json manifest = ReadJsonFile(ManifestPath(), "move it away to start this workspace afresh");
  if (!manifest.is_object() || (manifest.contains("format") && manifest["format"] != "sparsenvs-manifest"))
    throw Error(Msg() << ManifestPath().string() << ": not a sparsenvs manifest (is this folder another tool's?)");
  if (manifest.contains("version") && (!manifest["version"].is_number_integer() || manifest["version"].get<int64_t>() > 1))
    throw Error(Msg() << ManifestPath().string() << ": manifest version " << manifest["version"].dump()
                      << " is not one this sparsenvs reads (1); it was written by a newer sparsenvs");
  if (manifest.contains("stages") && !manifest["stages"].is_object())
    throw Error(Msg() << ManifestPath().string() << ": 'stages' is not an object; move the file away to start this workspace afresh");
  return manifest;
}

std::optional<StageRecord> Workspace::ReadStage(const std::string& stage) const {
  const json manifest = ReadManifest();
  if (!manifest.contains("stages") || !manifest["stages"].contains(stage)) return std::nullopt;
  const json& j = manifest["stages"][stage];
  StageRecord r;
  try {
    r.status = j.at("status").get<std::string>();
    r.params = j.value("params", json::object());
    r.inputs = j.value("inputs", std::map<std::string, std::string>{});
    r.outputs = j.value("outputs", std::map<std::string, std::string>{});
    r.seconds = j.value("seconds", 0.0);
    r.versions = j.value("versions", std::map<std::string, std::string>{});
    r.finished_at = j.value("finished_at", "");
    r.message = j.value("message", "");
  } catch (const json::exception& e) {
    throw Error(Msg() << ManifestPath().string() << ": stage '" << stage << "' record is malformed (" << e.what() << ")");
  }
  return r;
}

void Workspace::WriteStage(const std::string& stage, const StageRecord& r) const {
  json manifest = ReadManifest();
  manifest["format"] = "sparsenvs-manifest";
  manifest["version"] = 1;
  manifest["sparsenvs_version"] = kVersion;
  manifest["stages"][stage] = {{"status", r.status}, {"params", r.params}, {"inputs", r.inputs}, {"outputs", r.outputs},
                               {"seconds", r.seconds}, {"versions", r.versions}, {"finished_at", r.finished_at},
                               {"message", r.message}};
  WriteFileAtomic(ManifestPath(), manifest.dump(2) + "\n");
}

std::string Workspace::Relative(const fs::path& path) const { return fs::relative(path, root_).generic_string(); }

std::string UtcNow() {
  const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buffer[32];
  std::strftime(buffer, sizeof(buffer), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buffer;
}

}  // namespace sparsenvs
