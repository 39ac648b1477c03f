#include "io/workspace.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace sparsenvs
