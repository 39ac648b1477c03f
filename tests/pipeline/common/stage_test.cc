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

// A record of the kinds a stage's record holds: options always written, an option added later
// (written when set, absent reads as its initial value), and a value resolved as the stage ran.
struct ExampleRecord {
  std::string checkpoint;
  int resolution = 504;
  double feature_scale = 1;
  std::string resolved_path;
  template <typename F>
  static void Fields(F&& f) {
    f("checkpoint", &ExampleRecord::checkpoint, Recorded::kAlways), f("resolution", &ExampleRecord::resolution, Recorded::kAlways),
        f("feature_scale", &ExampleRecord::feature_scale, Recorded::kWhenSet),
        f("resolved_path", &ExampleRecord::resolved_path, Recorded::kResolved);
  }
};

TEST(StageTest, ARecordIsWrittenReadAndComparedFromItsOneFieldList) {
  ExampleRecord r{"default", 504, 1, ""};
  EXPECT_EQ(RecordParams(r), nlohmann::json({{"checkpoint", "default"}, {"resolution", 504}}));  // unset fields left out
  r.feature_scale = 2, r.resolved_path = "/weights/default.ckpt";
  const nlohmann::json written = RecordParams(r);
  EXPECT_EQ(written, nlohmann::json({{"checkpoint", "default"}, {"resolution", 504}, {"feature_scale", 2}, {"resolved_path", "/weights/default.ckpt"}}));
  const ExampleRecord back = ReadRecord<ExampleRecord>(written);
  EXPECT_EQ(back.checkpoint, "default");
  EXPECT_EQ(back.feature_scale, 2);
  EXPECT_EQ(back.resolved_path, "/weights/default.ckpt");
  EXPECT_EQ(ReadRecord<ExampleRecord>(nlohmann::json::object()).resolution, 504);  // absent: the initial value
  EXPECT_EQ(ReadRecord<ExampleRecord>(nlohmann::json::object()).feature_scale, 1);

  EXPECT_TRUE(RecordMatches(r, written));
  ExampleRecord other_path = r;
  other_path.resolved_path = "elsewhere";  // resolved values are never compared
  EXPECT_TRUE(RecordMatches(other_path, written));
  ExampleRecord other_resolution = r;
  other_resolution.resolution = 1008;
  EXPECT_FALSE(RecordMatches(other_resolution, written));
  // An option written when set matches a record without it only at its initial value.
  const nlohmann::json older = {{"checkpoint", "default"}, {"resolution", 504}};
  EXPECT_FALSE(RecordMatches(r, older));
  r.feature_scale = 1;
  EXPECT_TRUE(RecordMatches(r, older));
  // A record without an always-written key is out of date, whatever the wanted value.
  EXPECT_FALSE(RecordMatches(r, nlohmann::json({{"checkpoint", "default"}})));
  // An integer in the record equals the same number wanted as a double.
  r.feature_scale = 2;
  EXPECT_TRUE(RecordMatches(r, nlohmann::json({{"checkpoint", "default"}, {"resolution", 504}, {"feature_scale", 2.0}})));
}

// A record inside a record is written as an object of all its fields.
struct ExampleInner {
  int rays = 0;
  double weight = 0;
  template <typename F>
  static void Fields(F&& f) {
    f("rays", &ExampleInner::rays, Recorded::kAlways), f("weight", &ExampleInner::weight, Recorded::kAlways);
  }
};
struct ExampleOuter {
  bool on = false;
  ExampleInner inner;
  template <typename F>
  static void Fields(F&& f) {
    f("on", &ExampleOuter::on, Recorded::kAlways), f("inner", &ExampleOuter::inner, Recorded::kWhenSet);
  }
};

TEST(StageTest, ARecordOfTheWrongKindOrRangeIsOneErrorNamingItsKey) {
  const ExampleOuter set{true, {64, 0.5}};
  EXPECT_EQ(RecordParams(set), nlohmann::json({{"on", true}, {"inner", {{"rays", 64}, {"weight", 0.5}}}}));
  EXPECT_EQ(RecordParams(ExampleOuter{}), nlohmann::json({{"on", false}}));
  EXPECT_EQ(ReadRecord<ExampleOuter>(RecordParams(set)).inner.rays, 64);
  EXPECT_TRUE(RecordMatches(set, RecordParams(set)));
  // Each of these would be nlohmann's type_error, or undefined behaviour converting the number.
  const std::vector<std::pair<nlohmann::json, std::string>> bad = {
      {{{"on", "yes"}}, "manifest.json: infer.on is string"},
      {{{"on", true}, {"inner", 3}}, "infer.inner is number 3"},
      {{{"on", true}, {"inner", {{"rays", 1e300}}}}, "infer.inner.rays is number 1e+300"},
      {{{"on", true}, {"inner", {{"rays", 4294967296LL}}}}, "infer.inner.rays is number 4294967296"},
      {{{"on", true}, {"inner", {{"rays", -4294967296LL}}}}, "infer.inner.rays is number -4294967296"},
      {{{"on", true}, {"inner", {{"weight", nullptr}}}}, "infer.inner.weight is null"},
      {nlohmann::json::array(), "infer is array"},
  };
  for (const auto& [params, message] : bad)
    testing::ExpectError([&] { ReadRecord<ExampleOuter>(params, "manifest.json: infer"); }, message);
  EXPECT_FALSE(RecordMatches(set, nlohmann::json::array()));
  EXPECT_EQ(ReadRecord<ExampleRecord>({{"resolution", -3}}).resolution, -3);  // in range, whatever it means
}

TEST(StageTest, AStageIsUpToDateWhileItsParamsInputsAndOutputsAreUnchanged) {
  testing::TempDir dir;
  const Workspace ws(dir / "ws");
  WriteFileAtomic(ws.root() / "scene/poses.txt", "pose");
  const StageTimer timer;
  const ExampleRecord params{"default", 504, 1, ""};
  const std::map<std::string, std::string> inputs = {{"photo.jpg", "digest-a"}};
  ws.WriteStage("infer", DoneRecord(ws, RecordParams(params), inputs, {ws.root() / "scene/poses.txt"}, timer));
  EXPECT_TRUE(StageUpToDate(ws, "infer", params, &inputs));
  EXPECT_TRUE(StageUpToDate(ws, "infer", params, nullptr));  // inputs not compared when not given
  EXPECT_FALSE(StageUpToDate(ws, "infer", ExampleRecord{"default", 1008, 1, ""}, &inputs));
  const std::map<std::string, std::string> other_inputs = {{"photo.jpg", "digest-b"}};
  EXPECT_FALSE(StageUpToDate(ws, "infer", params, &other_inputs));
  EXPECT_FALSE(StageUpToDate(ws, "render", params, nullptr));  // no record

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
  EXPECT_FALSE(StageUpToDate(ws, "sfm", NoOptionsRecord{}, nullptr));
  testing::ExpectError([&] { RequireStage(ws, "sfm", "normalize"); }, "normalize needs the sfm stage; run `sparsenvs sfm --workspace");
  EXPECT_EQ(RequireStage(ws, "infer", "render").params, RecordParams(params));
}

}  // namespace
}  // namespace sparsenvs
