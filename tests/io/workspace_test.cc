#include "io/workspace.h"

#include <gtest/gtest.h>

#include <algorithm>

#include "io/atomic_file.h"
#include "io/check.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

TEST(WorkspaceTest, ManifestKeepsEveryStage) {
  testing::TempDir dir;
  const Workspace ws(dir / "ws");
  EXPECT_FALSE(ws.ReadStage("import"));
  EXPECT_FALSE(fs::exists(ws.root())) << "reading must not create the workspace";
  StageRecord a;
  a.status = "done";
  a.params = {{"factor", 8}};
  a.inputs = {{"x/poses_bounds.npy", "0123"}};
  a.outputs = {{"scene", "abcd"}};
  a.seconds = 1.5;
  a.versions = {{"colmap", "3.8"}};
  ws.WriteStage("import", a);
  StageRecord b = a;
  b.status = "failed";
  ws.WriteStage("export-llff", b);
  const auto read = ws.ReadStage("import");
  ASSERT_TRUE(read);
  EXPECT_EQ(read->status, "done");
  EXPECT_EQ(read->params["factor"], 8);
  EXPECT_EQ(read->inputs, a.inputs);
  EXPECT_EQ(read->outputs, a.outputs);
  EXPECT_EQ(read->seconds, 1.5);
  EXPECT_EQ(read->versions.at("colmap"), "3.8");
  EXPECT_EQ(ws.ReadStage("export-llff")->status, "failed");
  // Atomic writes leave no temporary files behind.
  for (const auto& entry : fs::directory_iterator(ws.root()))
    EXPECT_EQ(entry.path().filename(), "manifest.json");
}

TEST(WorkspaceTest, ForeignOrMalformedManifestIsAnError) {
  testing::TempDir dir;
  const Workspace ws(dir.path());
  testing::WriteBytes(ws.ManifestPath(), "{\"format\": \"something-else\"}");
  EXPECT_THROW(ws.ReadManifest(), Error);
  testing::WriteBytes(ws.ManifestPath(), "{\"format\": ");
  try {
    ws.ReadManifest();
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("manifest.json"), std::string::npos);
  }
}

TEST(WorkspaceTest, RequireSceneSaysWhatToRun) {
  testing::TempDir dir;
  try {
    Workspace(dir.path()).RequireScene();
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("import-llff"), std::string::npos);
  }
}

TEST(AtomicFileTest, ReplaceDirectorySwapsContents) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "target" / "old.txt", "old");
  const fs::path staged = MakeStagingDirectory(dir / "target");
  WriteFileAtomic(staged / "new.txt", "new");
  ReplaceDirectory(staged, dir / "target");
  EXPECT_FALSE(fs::exists(dir / "target" / "old.txt"));
  EXPECT_EQ(ReadFile(dir / "target" / "new.txt"), "new");
  int entries = 0;
  for (const auto& e : fs::directory_iterator(dir.path())) entries += e.is_directory();
  EXPECT_EQ(entries, 1) << "staging and old folders are gone";
}

// A StagedDirectory that is never committed (a throw on the way) leaves nothing beside the target,
// and the target as it was; committed, it is the target (or the other folder it was committed to).
TEST(AtomicFileTest, StagedDirectoryRemovesItselfUnlessCommitted) {
  testing::TempDir dir;
  testing::WriteBytes(dir / "target" / "old.txt", "old");
  auto entries = [&] {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir.path())) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
  };
  try {
    StagedDirectory staged(dir / "target");
    WriteFileAtomic(staged / "half.txt", "half");
    EXPECT_EQ(entries().size(), 2u);
    throw Error("a stage fails midway");
  } catch (const Error&) {
  }
  EXPECT_EQ(entries(), (std::vector<std::string>{"target"}));
  EXPECT_EQ(ReadFile(dir / "target" / "old.txt"), "old");
  {
    StagedDirectory staged(dir / "target");
    WriteFileAtomic(staged / "new.txt", "new");
    staged.Commit();
    EXPECT_THROW(staged.Commit(), Error);  // once only
  }
  EXPECT_EQ(entries(), (std::vector<std::string>{"target"}));
  EXPECT_FALSE(fs::exists(dir / "target" / "old.txt"));
  EXPECT_EQ(ReadFile(dir / "target" / "new.txt"), "new");
  {
    StagedDirectory staged(dir / "target");
    WriteFileAtomic(staged / "refused.txt", "why");
    staged.CommitTo(dir / "target.refused");
  }
  EXPECT_EQ(entries(), (std::vector<std::string>{"target", "target.refused"}));
  EXPECT_EQ(ReadFile(dir / "target.refused" / "refused.txt"), "why");
}

}  // namespace
}  // namespace sparsenvs
