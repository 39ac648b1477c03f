// What every stage relies on: which folders may become a workspace, one writer at a time with the
// leftovers of a killed run cleared, and when a stage's record says it need not run again.
#include "pipeline/common/stage.h"

#include <gtest/gtest.h>

#include <unistd.h>

#include "io/atomic_file.h"
#include "io/check.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

TEST(StageTest, OnlyNewEmptyOrSparsenvsFoldersBecomeWorkspaces) {
  testing::TempDir dir;
  EXPECT_NO_THROW(CheckWorkspaceUsable(Workspace(dir / "new")));
  fs::create_directories(dir / "empty");
  EXPECT_NO_THROW(CheckWorkspaceUsable(Workspace(dir / "empty")));
  WriteFileAtomic(dir / "photos/IMG_1.jpg", "user data");
  testing::ExpectError([&] { CheckWorkspaceUsable(Workspace(dir / "photos")); }, "photos: folder is not empty and is not a sparsenvs workspace");
  WriteFileAtomic(dir / "file", "x");
  testing::ExpectError([&] { CheckWorkspaceUsable(Workspace(dir / "file")); }, "exists and is not a folder");
  // What a killed first run leaves (the lock, a staging folder) is still a new workspace.
  fs::create_directories(dir / "killed/colmap.tmp-1234");
  WriteFileAtomic(dir / "killed" / kLockFileName, "999999\n");
  EXPECT_NO_THROW(CheckWorkspaceUsable(Workspace(dir / "killed")));
}

TEST(StageTest, TheLockAdmitsOneLiveWriterAndClearsAKilledRunsLeftovers) {
  testing::TempDir dir;
  const Workspace ws(dir / "ws");
  {
    const WorkspaceLock lock(ws);
    EXPECT_TRUE(fs::exists(ws.root() / kLockFileName));
    // A second writer while this process (alive) holds it.
    testing::ExpectError([&] { WorkspaceLock second(ws); }, "is busy: sparsenvs (pid " + std::to_string(::getpid()) + ")");
  }
  // The folder made only for the lock goes again with it.
  EXPECT_FALSE(fs::exists(ws.root()));

  // A killed run: a stale lock (no such pid), a staged folder, and a folder a swap moved aside
  // ("renders.old.tmp-*" without "renders"), which is put back.
  StageRecord done;
  done.status = "done";
  ws.WriteStage("sfm", done);
  WriteFileAtomic(ws.root() / kLockFileName, "2147483646\n");
  WriteFileAtomic(ws.root() / "colmap.tmp-77/partial.bin", "half");
  WriteFileAtomic(ws.root() / "renders.old.tmp-77/view.png", "the old render");
  {
    const WorkspaceLock lock(ws);
    EXPECT_FALSE(fs::exists(ws.root() / "colmap.tmp-77"));
    EXPECT_FALSE(fs::exists(ws.root() / "renders.old.tmp-77"));
    EXPECT_EQ(ReadFile(ws.root() / "renders/view.png"), "the old render");
  }
  EXPECT_FALSE(fs::exists(ws.root() / kLockFileName));
  EXPECT_TRUE(fs::exists(ws.ManifestPath()));  // a workspace with a record stays
}

TEST(StageTest, AStageIsUpToDateWhileItsParamsInputsAndOutputsAreUnchanged) {
  testing::TempDir dir;
  const Workspace ws(dir / "ws");
  WriteFileAtomic(ws.root() / "scene/poses.txt", "pose");
  const StageTimer timer;
  const nlohmann::json params = {{"resolution", 504}, {"checkpoint", "default"}};
  const std::map<std::string, std::string> inputs = {{"photo.jpg", "digest-a"}};
  ws.WriteStage("infer", DoneRecord(ws, params, inputs, {ws.root() / "scene/poses.txt"}, timer));
  EXPECT_TRUE(StageUpToDate(ws, "infer", params, &inputs));
  EXPECT_TRUE(StageUpToDate(ws, "infer", params, nullptr));  // inputs not compared when not given
  EXPECT_TRUE(StageUpToDate(ws, "infer", {{"resolution", 504}}, &inputs));  // a subset of the params
  EXPECT_FALSE(StageUpToDate(ws, "infer", {{"resolution", 1008}, {"checkpoint", "default"}}, &inputs));
  const std::map<std::string, std::string> other_inputs = {{"photo.jpg", "digest-b"}};
  EXPECT_FALSE(StageUpToDate(ws, "infer", params, &other_inputs));
  EXPECT_FALSE(StageUpToDate(ws, "render", params, nullptr));  // no record
  // A key the record lacks (an option newer than the record) matches only the value its absence means.
  EXPECT_FALSE(StageUpToDate(ws, "infer", {{"feature_scale", 1}}, nullptr));
  EXPECT_TRUE(StageUpToDate(ws, "infer", {{"feature_scale", 1}}, nullptr, {{"feature_scale", 1}}));
  EXPECT_FALSE(StageUpToDate(ws, "infer", {{"feature_scale", 2}}, nullptr, {{"feature_scale", 1}}));

  // An output changed by hand: out of date; changed by a later stage that records it: still fine.
  WriteFileAtomic(ws.root() / "scene/poses.txt", "edited");
  EXPECT_FALSE(StageUpToDate(ws, "infer", params, &inputs));
  StageRecord later = DoneRecord(ws, nlohmann::json::object(), {}, {ws.root() / "scene/poses.txt"}, timer);
  later.finished_at = "9999-01-01T00:00:00Z";
  ws.WriteStage("register", later);
  EXPECT_TRUE(StageUpToDate(ws, "infer", params, &inputs));
  fs::remove(ws.root() / "scene/poses.txt");
  EXPECT_FALSE(StageUpToDate(ws, "infer", params, &inputs));  // an output gone

  // A failed record is never up to date, and RequireStage names the command that makes it.
  StageRecord failed;
  failed.status = "failed";
  ws.WriteStage("sfm", failed);
  EXPECT_FALSE(StageUpToDate(ws, "sfm", nlohmann::json::object(), nullptr));
  testing::ExpectError([&] { RequireStage(ws, "sfm", "normalize"); }, "normalize needs the sfm stage; run `sparsenvs sfm --workspace");
  EXPECT_EQ(RequireStage(ws, "infer", "render").params, params);
}

}  // namespace
}  // namespace sparsenvs
