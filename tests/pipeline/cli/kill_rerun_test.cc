// SIGKILL at several points of `sparsenvs run`, then the same command again: the rerun finishes, no
// stage trusts what the killed one left half-written, and the outputs equal an uninterrupted run's
// (byte for byte where the work is deterministic: fine-tuning resumes from its last checkpoint
// exactly, rendering is a pure function of the weights; COLMAP is not, so after a kill during sfm
// the poses are held to the scene's known cameras instead).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <functional>
#include <nlohmann/json.hpp>
#include <thread>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/scene.h"
#include "io/workspace.h"
#include "pipeline/sfm/pose_error.h"
#include "tests/pipeline/tiny_weights.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

// Starts the CLI in a process group of its own, waits until `ready()` holds, then SIGKILLs the
// whole group (COLMAP included, as a closed terminal would). Returns false if the run ended first.
bool KillWhen(const std::vector<std::string>& args, const fs::path& log, const std::function<bool()>& ready) {
  const pid_t pid = testing::SpawnCli(args, log, {}, /*own_process_group=*/true);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  int status = 0;
  while (std::chrono::steady_clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) return false;
    if (ready()) {
      kill(-pid, SIGKILL);
      waitpid(pid, &status, 0);
      return WIFSIGNALED(status);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  kill(-pid, SIGKILL);
  waitpid(pid, &status, 0);
  ADD_FAILURE() << "the run never reached the kill point; log:\n" << ReadFile(log);
  return false;
}

// A staging folder `<name>.tmp-*` under `dir` holding `inside` (a relative path), if any.
bool StagedHolds(const fs::path& dir, const std::string& name, const std::string& inside) {
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string f = entry.path().filename().string();
    if (f.rfind(name + ".tmp-", 0) == 0 && fs::exists(entry.path() / inside, ec)) return true;
  }
  return false;
}

std::map<std::string, std::string> Renders(const fs::path& ws) {
  auto views = testing::Snapshot(ws / "renders/views"), path = testing::Snapshot(ws / "renders/path");
  for (const auto& [k, v] : path) views["path/" + k] = v;
  return views;
}

struct Scene10 {
  testing::TempDir dir;
  std::string ckpt;
  Scene10() {
    testing::WriteSyntheticLlffScene(dir / "scene", 10, 256, 192, 8);  // 32 x 24, views 0 and 8 held out
    ckpt = testing::SaveTinyCheckpoint((dir / "tiny.ckpt").string());
  }
  // A workspace with the scene imported; `run` then starts at infer.
  fs::path Workspace(const std::string& name) {
    const fs::path ws = dir / name;
    const auto r = testing::RunCli({"import-llff", "--scene", (dir / "scene").string(), "--workspace", ws.string(), "--factor", "8"});
    EXPECT_EQ(r.status, 0) << r.err;
    return ws;
  }
  std::vector<std::string> Run(const fs::path& ws) const {
    return {"run", "--workspace", ws.string(), "--checkpoint", ckpt, "--resolution", "32", "--finetune", "120", "--path-frames", "12",
            "--path-size", "96", "--render-scale", "1"};
  }
};

TEST(KillRerunTest, KilledDuringFinetuningOrRenderingARerunGivesTheUninterruptedResult) {
  Scene10 s;
  const fs::path reference = s.Workspace("reference");
  const auto r = testing::RunCli(s.Run(reference));
  ASSERT_EQ(r.status, 0) << r.err;
  const auto expected = Renders(reference);
  ASSERT_EQ(expected.size(), 2u * 2 + 12) << "2 views with their depth maps and 12 path frames";

  struct KillPoint {
    std::string name;
    std::function<bool(const fs::path&)> ready;
  };
  const std::vector<KillPoint> points = {
      {"during fine-tuning, after its first checkpoint",
       [](const fs::path& ws) {
         // The checkpoint is written before the log: either may be missing or mid-rename.
         try {
           return fs::exists(ws / "model/finetune/latest.ckpt") && ReadFile(ws / "model/finetune/train_log.csv").find("\n60,") != std::string::npos;
         } catch (const Error&) {
           return false;
         }
       }},
      {"during rendering of the camera path", [](const fs::path& ws) { return StagedHolds(ws, "renders", "path/005.png"); }},
  };
  for (const KillPoint& point : points) {
    SCOPED_TRACE(point.name);
    const fs::path ws = s.Workspace("killed " + std::to_string(&point - points.data()));
    ASSERT_TRUE(KillWhen(s.Run(ws), s.dir / "killed.log", [&] { return point.ready(ws); })) << ReadFile(s.dir / "killed.log");
    EXPECT_FALSE(Workspace(ws).ReadStage("eval")) << "the killed run cannot have finished";
    const auto again = testing::RunCli(s.Run(ws));
    ASSERT_EQ(again.status, 0) << again.err;
    EXPECT_EQ(Renders(ws), expected) << again.out;
    // Nothing of the killed run is left behind: no staging folders, no lock.
    for (const auto& entry : fs::directory_iterator(ws)) {
      const std::string name = entry.path().filename().string();
      EXPECT_EQ(name.find(".tmp-"), std::string::npos) << name;
      EXPECT_NE(name, ".sparsenvs.lock");
    }
  }
}

TEST(KillRerunTest, KilledDuringSfmARerunStartsSfmAfreshAndFindsTheKnownCameras) {
  if (!testing::HaveProgram("colmap")) {
    if (std::getenv("SPARSENVS_REQUIRE_DATA")) FAIL() << "colmap is not installed (bash scripts/setup.sh)";
    GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  }
  testing::TempDir dir;
  const Scene truth = testing::WriteRoomCornerPhotos(dir / "photos", 3);
  const std::string ckpt = testing::SaveTinyCheckpoint((dir / "tiny.ckpt").string());
  const fs::path ws = dir / "ws";
  const std::vector<std::string> run = {"run", "--images", (dir / "photos").string(), "--workspace", ws.string(), "--checkpoint", ckpt,
                                        "--resolution", "32", "--path-frames", "0", "--focal-px", "560"};
  ASSERT_TRUE(KillWhen(run, dir / "killed.log", [&] { return StagedHolds(ws, "colmap", "logs/exhaustive_matcher.log"); }))
      << ReadFile(dir / "killed.log");
  EXPECT_FALSE(Workspace(ws).ReadStage("sfm")) << "a killed sfm records nothing";
  const auto again = testing::RunCli(run);
  ASSERT_EQ(again.status, 0) << again.err;
  EXPECT_NE(again.out.find("registered 3/3"), std::string::npos) << again.out;
  const Scene estimated = ReadSceneJson(ws / "scene/cameras.json");
  for (const PoseError& e : ComparePoses(estimated, truth)) {
    EXPECT_LT(e.relative_rotation_deg, 0.2) << e.name;
    EXPECT_LT(e.centre_percent, 0.5) << e.name;
  }
  EXPECT_TRUE(fs::exists(ws / "metrics/metrics.json"));
}

}  // namespace
}  // namespace sparsenvs
