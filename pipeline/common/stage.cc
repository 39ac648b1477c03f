#include "pipeline/common/stage.h"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <optional>
#include <vector>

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
  bool empty = true;
  // A folder holding only what a command killed before its first record leaves (the lock, staging
  // folders) is still a new workspace: the lock clears the leftovers.
  for (const auto& entry : fs::directory_iterator(root, ec)) {
    const std::string name = entry.path().filename().string();
    if (name != kLockFileName && name.find(".tmp-") == std::string::npos) empty = false;
  }
  if (!empty)
    throw Error(Msg() << root.string() << ": folder is not empty and is not a sparsenvs workspace (no manifest.json); "
                      << "choose an empty or new folder");
}

namespace {

// Leftovers of a run that was killed while it staged or swapped something (see io/atomic_file).
std::vector<fs::path> Leftovers(const fs::path& root) {
  std::vector<fs::path> found;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (it->path().filename().string().find(".tmp-") != std::string::npos) {
      found.push_back(it->path());
      it.disable_recursion_pending();
    }
  }
  return found;
}

void ClearLeftovers(const fs::path& root) {
  // First put back what a swap moved aside, then remove what was staged (also inside those).
  for (const fs::path& p : Leftovers(root)) {
    const std::string name = p.filename().string();
    const size_t old = name.find(".old.tmp-");
    const fs::path original = p.parent_path() / name.substr(0, old);
    if (old != std::string::npos && !fs::exists(original)) {
      fs::rename(p, original);
      std::fprintf(stderr, "sparsenvs: restored %s, moved aside by a run that was stopped\n", original.string().c_str());
    }
  }
  std::error_code ec;
  for (const fs::path& p : Leftovers(root)) fs::remove_all(p, ec);
}

}  // namespace

WorkspaceLock::WorkspaceLock(const Workspace& workspace) {
  CheckWorkspaceUsable(workspace);
  created_ = !fs::exists(workspace.root());
  fs::create_directories(workspace.root());
  path_ = workspace.root() / kLockFileName;
  for (int attempt = 0; attempt < 2; ++attempt) {
    const int fd = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_EXCL, 0644);
    if (fd >= 0) {
      const std::string pid = std::to_string(::getpid()) + "\n";
      const bool written = ::write(fd, pid.data(), pid.size()) == static_cast<ssize_t>(pid.size());
      ::close(fd);
      if (!written) throw Error(Msg() << path_.string() << ": cannot write the lock file");
      ClearLeftovers(workspace.root());
      return;
    }
    if (errno != EEXIST) throw Error(Msg() << path_.string() << ": cannot create the lock file (" << std::strerror(errno) << ")");
    std::ifstream in(path_);
    long holder = 0;
    in >> holder;
    if (holder > 0 && (::kill(static_cast<pid_t>(holder), 0) == 0 || errno == EPERM))
      throw Error(Msg() << workspace.root().string() << ": is busy: sparsenvs (pid " << holder
                        << ") is writing it; wait for it to finish, or remove " << path_.string() << " if no such process runs");
    std::fprintf(stderr, "sparsenvs: taking over a stale lock of pid %ld in %s\n", holder, workspace.root().string().c_str());
    fs::remove(path_);
  }
  throw Error(Msg() << path_.string() << ": could not take the lock");
}

WorkspaceLock::~WorkspaceLock() {
  std::error_code ec;
  fs::remove(path_, ec);
  // A folder made only to hold the lock of a command that then wrote nothing goes again.
  if (created_ && fs::is_empty(path_.parent_path(), ec)) fs::remove(path_.parent_path(), ec);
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

StageRecord RequireStage(const Workspace& ws, const std::string& stage, const std::string& needed_by) {
  const std::optional<StageRecord> record = ws.ReadStage(stage);
  if (!record || record->status != "done")
    throw Error(Msg() << ws.root().string() << ": " << needed_by << " needs the " << stage << " stage; run `sparsenvs " << stage
                      << " --workspace " << ws.root().string() << "` first");
  return *record;
}

bool StageRecordCurrent(const Workspace& ws, const std::string& stage, const std::function<bool(const nlohmann::json&)>& params_match,
                        const std::map<std::string, std::string>* inputs) {
  const std::optional<StageRecord> r = ws.ReadStage(stage);
  if (!r || r->status != "done" || !params_match(r->params)) return false;
  if (inputs && r->inputs != *inputs) return false;
  const nlohmann::json stages = ws.ReadManifest().value("stages", nlohmann::json::object());
  for (const auto& [path, digest] : r->outputs) {
    const fs::path p = ws.root() / path;
    if (!fs::exists(p)) return false;
    if ((fs::is_directory(p) ? DigestDirectory(p) : DigestFile(p)) == digest) continue;
    bool rewritten = false;
    for (const auto& [other, record] : stages.items()) {
      if (other == stage || !record.is_object()) continue;
      const auto finished = record.find("finished_at"), outputs = record.find("outputs");
      rewritten = rewritten || (finished != record.end() && finished->is_string() && finished->get<std::string>() > r->finished_at &&
                                outputs != record.end() && outputs->is_object() && outputs->contains(path));
    }
    if (!rewritten) return false;
  }
  return true;
}

}  // namespace sparsenvs
