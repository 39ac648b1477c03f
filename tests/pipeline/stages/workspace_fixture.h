#pragma once
// The workspace the stage tests share (with the stages' headers: every test runs several stages): an imported 10-view LLFF scene with tiny weights.
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "pipeline/stages/eval_stage.h"
#include "pipeline/stages/finetune.h"
#include "pipeline/stages/infer.h"
#include "pipeline/stages/render_stage.h"
#include "pipeline/stages/run.h"
#include "pipeline/sfm/import.h"
#include "tests/pipeline/tiny_weights.h"
#include "tests/test_support.h"

namespace sparsenvs::fixtures {
namespace fs = std::filesystem;

// A workspace holding an imported 10-view LLFF scene (views 0 and 8 are test views) and tiny weights.
struct Fixture {
  testing::TempDir dir;
  std::string ws, ckpt;
  Fixture() {
    testing::WriteSyntheticLlffScene(dir / "scene", 10, 256, 192, 8);  // 32 x 24
    ImportLlffOptions import;
    import.scene = (dir / "scene").string();
    import.workspace = ws = (dir / "ws").string();
    import.factor = 8;
    ImportLlff(import);
    ckpt = testing::SaveTinyCheckpoint((dir / "tiny.ckpt").string());
  }
};

// A short fine-tune of the fixture's workspace: small batches, a checkpoint every 10 steps.
inline FinetuneOptions TinyFinetune(const std::string& ws, int steps) {
  FinetuneOptions o;
  o.workspace = ws;
  o.steps = steps;
  o.batch_rays = 32;
  o.checkpoint_every = 10;
  return o;
}

// PSNR written out from its definition, independent of pipeline/metrics.
inline double ReferencePsnr(const fs::path& a, const fs::path& b) {
  const cv::Mat x = cv::imread(a.string()), y = cv::imread(b.string());
  double se = 0;
  for (int r = 0; r < x.rows; ++r)
    for (int c = 0; c < x.cols * 3; ++c) {
      const double d = (x.ptr<uint8_t>(r)[c] - y.ptr<uint8_t>(r)[c]) / 255.0;
      se += d * d;
    }
  return -10 * std::log10(se / (x.rows * x.cols * 3));
}

}  // namespace sparsenvs::fixtures
