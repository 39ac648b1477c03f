#pragma once
// What every stage shares: timing, the manifest record, and the rule that a workspace folder
// belongs to sparsenvs before anything is written into it.
#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "io/workspace.h"
#include "pipeline/common/stage_record.h"

namespace sparsenvs {

// Refuses a folder that is a file, or a non-empty folder without a sparsenvs manifest (it is the
// user's data or another tool's), before a stage writes anything.
void CheckWorkspaceUsable(const Workspace& workspace);

// One writer per workspace: holds <ws>/.sparsenvs.lock (holding the pid) while it lives. A lock of
// a process that no longer exists is stale and taken over. Once held, leftovers of a killed run are
// cleared: staged "*.tmp-*" folders and files are removed, and a folder that a swap had moved aside
// ("X.old.tmp-*" without X) is put back.
class WorkspaceLock {
 public:
  // Checks the folder with CheckWorkspaceUsable first; throws sparsenvs::Error when another live
  // process holds the lock.
  explicit WorkspaceLock(const Workspace& workspace);
  ~WorkspaceLock();
  WorkspaceLock(const WorkspaceLock&) = delete;
  WorkspaceLock& operator=(const WorkspaceLock&) = delete;

 private:
  std::filesystem::path path_;
  bool created_ = false;
};

constexpr char kLockFileName[] = ".sparsenvs.lock";

class StageTimer {
 public:
  StageTimer() : start_(std::chrono::steady_clock::now()) {}
  double Seconds() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }

 private:
  std::chrono::steady_clock::time_point start_;
};

// What every stage begins with: its clock started, and its workspace checked as one sparsenvs may
// write into (CheckWorkspaceUsable).
struct StageStart {
  explicit StageStart(const std::filesystem::path& workspace) : ws(workspace) { CheckWorkspaceUsable(ws); }
  StageTimer timer;
  Workspace ws;
};

// A "done" record with the outputs' digests (workspace-relative), seconds and tool versions.
StageRecord DoneRecord(const Workspace& workspace, const nlohmann::json& params,
                       const std::map<std::string, std::string>& inputs, const std::vector<std::filesystem::path>& outputs,
                       const StageTimer& timer);

// The stage's record when it is done; otherwise an error naming the command that produces it.
StageRecord RequireStage(const Workspace& workspace, const std::string& stage, const std::string& needed_by);

// Whether `stage` need not run again: its record is done, its params satisfy `params_match` (and
// its inputs are `inputs`, where given), and each of its outputs still has the recorded digest or
// was since rewritten by a later stage that records it too (register adds photos and poses to
// sfm's folders).
bool StageRecordCurrent(const Workspace& workspace, const std::string& stage, const std::function<bool(const nlohmann::json&)>& params_match,
                        const std::map<std::string, std::string>* inputs);

// StageRecordCurrent with params that hold the options of `wanted` (RecordMatches).
template <typename Record>
bool StageUpToDate(const Workspace& workspace, const std::string& stage, const Record& wanted,
                   const std::map<std::string, std::string>* inputs) {
  return StageRecordCurrent(workspace, stage, [&](const nlohmann::json& params) { return RecordMatches(wanted, params); }, inputs);
}

// The record of a stage without options (register, normalize).
struct NoOptionsRecord {
  template <typename F>
  static void Fields(F&&) {}
};

}  // namespace sparsenvs
