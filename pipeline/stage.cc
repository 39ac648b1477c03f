#include "pipeline/stage.h"

#include "io/check.h"
#include "io/digest.h"
#include "sparsenvs/version.h"

namespace sparsenvs {
namespace fs = std::filesystem;

void CheckWorkspaceUsable(const Workspace& workspace) {
  const fs::path& root = workspace.root();
  std::error_code ec;
  if (!fs::exists(root, ec)) return;
  if (!fs::is_directory(root, ec)) throw Error(Msg() << root.string() << ": exists and is not a folder; choose another --workspace");
  if (fs::exists(workspace.ManifestPath(), ec)) {
    workspace.ReadManifest();  // throws on a foreign or malformed manifest
    return;
  }
  if (!fs::is_empty(root, ec))
    throw Error(Msg() << root.string() << ": folder is not empty and is not a sparsenvs workspace (no manifest.json); "
                      << "choose an empty or new folder");
}

StageRecord DoneRecord(const Workspace& workspace, const nlohmann::json& params, const std::map<std::string, std::string>& inputs,
                       const std::vector<fs::path>& outputs, const StageTimer& timer) {
  StageRecord record;
  record.status = "done";
  record.params = params;
  record.inputs = inputs;
  for (const fs::path& output : outputs)
    record.outputs[workspace.Relative(output)] = fs::is_directory(output) ? DigestDirectory(output) : DigestFile(output);
  record.seconds = timer.Seconds();
  record.versions["sparsenvs"] = kVersion;
  record.finished_at = UtcNow();
  return record;
}

}  // namespace sparsenvs
