// COLMAP itself reads what we write: `colmap model_converter` turns our binary model into text
// that our reader gives back unchanged, and `colmap model_analyzer` accepts our text export.
#include <gtest/gtest.h>

#include <cstdlib>

#include "io/atomic_file.h"
#include "io/colmap_model.h"
#include "io/scene.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using testing::RunCli;

int RunShell(const std::string& command) { return std::system(("QT_QPA_PLATFORM=offscreen " + command).c_str()); }

TEST(ColmapCrossCheckTest, ColmapReadsOurModels) {
  if (!testing::HaveProgram("colmap")) {
    if (std::getenv("SPARSENVS_REQUIRE_DATA")) FAIL() << "colmap is not installed (bash scripts/setup.sh)";
    GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  }
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 6, 320, 240, 2);
  const auto ws = dir / "ws";
  ASSERT_EQ(RunCli({"import-llff", "--scene", (dir / "scene").string(), "--workspace", ws.string(), "--factor", "2"}).status, 0);
  ASSERT_EQ(RunCli({"export", "--workspace", ws.string(), "--format", "colmap-bin"}).status, 0);
  ASSERT_EQ(RunCli({"export", "--workspace", ws.string(), "--format", "colmap-txt"}).status, 0);

  fs::create_directories(dir / "converted");
  ASSERT_EQ(RunShell("colmap model_converter --input_path " + (ws / "export/colmap-bin/sparse/0").string() + " --output_path " +
                     (dir / "converted").string() + " --output_type TXT > " + (dir / "convert.log").string() + " 2>&1"),
            0)
      << ReadFile(dir / "convert.log");
  const ColmapModel ours = ReadColmapModel(ws / "export/colmap-bin/sparse/0");
  const ColmapModel theirs = ReadColmapModelText(dir / "converted");
  ASSERT_EQ(theirs.images.size(), 6u);
  ASSERT_EQ(theirs.cameras.size(), ours.cameras.size());
  for (const auto& [id, image] : ours.images) {
    const ColmapImage& t = theirs.images.at(id);
    EXPECT_EQ(t.name, image.name);
    EXPECT_LT((t.qvec - image.qvec).norm(), 1e-12);
    EXPECT_LT((t.tvec - image.tvec).norm(), 1e-12);
  }
  for (const auto& [id, camera] : ours.cameras) {
    ASSERT_EQ(theirs.cameras.at(id).params.size(), camera.params.size());
    for (size_t k = 0; k < camera.params.size(); ++k) EXPECT_NEAR(theirs.cameras.at(id).params[k], camera.params[k], 1e-9);
  }
  // The poses COLMAP read are the scene's: camera centres agree with cameras.json.
  const Scene scene = ReadSceneJson(ws / "scene/cameras.json");
  for (const auto& [id, t] : theirs.images) {
    const Rigid3 pose = RigidFromColmap(t.qvec, t.tvec);
    EXPECT_LT((pose.centre - scene.Find(t.name)->cam_from_world.centre).norm(), 1e-9) << t.name;
  }

  const auto log = dir / "analyzer.log";
  ASSERT_EQ(RunShell("colmap model_analyzer --path " + (ws / "export/colmap-txt/sparse/0").string() + " > " + log.string() + " 2>&1"), 0)
      << ReadFile(log);
  EXPECT_NE(ReadFile(log).find("Registered images: 6"), std::string::npos) << ReadFile(log);
}

}  // namespace
}  // namespace sparsenvs
