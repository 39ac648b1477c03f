// `cmake --install` into a fresh prefix gives a sparsenvs that runs the installed example from any
// directory with the installed default weights, not the source tree's.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "io/atomic_file.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

TEST(InstallTest, InstalledBinaryRunsTheInstalledExampleWithTheInstalledWeights) {
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed; run bash scripts/setup.sh";
  testing::TempDir dir;
  const fs::path prefix = dir / "prefix";
  auto r = testing::RunShell("cmake --install " + testing::Quote(SPARSENVS_BUILD_DIR) + " --prefix " + testing::Quote(prefix.string()));
  ASSERT_EQ(r.status, 0) << r.err;
  const fs::path binary = prefix / "bin/sparsenvs", example = prefix / "share/sparsenvs/examples/fern3";
  ASSERT_TRUE(fs::exists(binary));
  ASSERT_TRUE(fs::exists(example / "images"));
  ASSERT_FALSE(fs::is_empty(prefix / "share/sparsenvs/weights"));
  // The package's manual page and copyright file, where Debian's tools look for them.
  EXPECT_GT(fs::file_size(prefix / "share/man/man1/sparsenvs.1.gz"), 1000u);
  EXPECT_NE(ReadFile(prefix / "share/doc/sparsenvs/copyright").find("Upstream-Name: sparsenvs"), std::string::npos);

  // From a folder that is neither the source nor the build tree, on a small setting (the quality
  // of `run` is tested elsewhere; here it is where things are found).
  fs::create_directories(dir / "elsewhere");
  r = testing::RunShell("cd " + testing::Quote((dir / "elsewhere").string()) + " && " + testing::Quote(binary.string()) +
                        " run --images " + testing::Quote((example / "images").string()) + " --holdout " +
                        testing::Quote((example / "holdout/images").string()) +
                        " --workspace ws --resolution 252 --render-scale 0.5 --path-frames 0 --json");
  ASSERT_EQ(r.status, 0) << r.err;
  // --json: stdout is the metrics record alone (the stages' lines went to stderr).
  EXPECT_EQ(json::parse(r.out), json::parse(ReadFile(dir / "elsewhere/ws/metrics/metrics.json")));
  EXPECT_NE(r.err.find("run: eval"), std::string::npos) << r.err;
  const json manifest = json::parse(ReadFile(dir / "elsewhere/ws/manifest.json"));
  const std::string weights = manifest["stages"]["infer"]["params"]["weights_path"];
  EXPECT_EQ(weights.rfind((prefix / "share/sparsenvs/weights").string(), 0), 0u) << weights;
  const json metrics = json::parse(ReadFile(dir / "elsewhere/ws/metrics/metrics.json"));
  std::printf("installed run: %s\n", metrics.dump().substr(0, 300).c_str());
  EXPECT_TRUE(fs::exists(dir / "elsewhere/ws/metrics/report.html"));
}

}  // namespace
}  // namespace sparsenvs
