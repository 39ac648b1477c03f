// Data-parallel training over c10d/Gloo on loopback: 2 ranks, each rendering half of every global
// batch, end with the weights of 1 rank trained on the same global batches; a rank killed mid-run
// makes the other exit with an error line instead of waiting for ever. And the command's last line
// when a resumed run has nothing left to train.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <thread>

#include "io/atomic_file.h"
#include "pipeline/datagen/synth.h"
#include "pipeline/render/checkpoint.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

pid_t Spawn(const std::vector<std::string>& args, const fs::path& log, const std::string& threads) {
  return testing::SpawnCli(args, log, {{"OMP_NUM_THREADS", threads}});
}

// Exit status of `pid`, or -1 when it is still running after `seconds` (then it is killed).
int Wait(pid_t pid, double seconds) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  int status = 0;
  while (std::chrono::steady_clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  return -1;
}

struct Fixture {
  testing::TempDir dir;
  int port = 20000 + static_cast<int>(getpid() % 5000) * 4;
  Fixture() {
    SynthOptions s;
    s.seed = 3, s.kind = "forward", s.out = (dir / "scene").string(), s.views = 6, s.width = 48, s.height = 36;
    Synthesize(s);
  }
  // Each run of ranks gets a port of its own (a closed store's port may linger in TIME_WAIT).
  void NextPort() { ++port; }
  std::vector<std::string> Train(const std::string& out, int steps, int world_size, int rank) const {
    return {"train", "--data", "", "--scene", (dir / "scene").string(), "--validation-scene", "none", "--out", (dir / out).string(),
            "--steps", std::to_string(steps), "--batch-rays", "64", "--max-image-size", "48", "--log-every", "1", "--checkpoint-every", "2",
            "--validate-every", "1000", "--net.enc_channels_1", "8", "--net.enc_channels_2", "8", "--net.enc_channels_3", "8",
            "--net.enc_channels_4", "16", "--net.feature_transformer_layers", "1", "--net.feature_transformer_heads", "2",
            "--net.feature_dim", "8", "--net.fusion_dim", "8", "--net.fusion_layers", "1", "--net.fusion_heads", "2", "--net.ray_heads", "2",
            "--net.density_hidden", "8", "--net.color_hidden", "8", "--net.coarse_samples", "6", "--net.fine_samples", "4",
            "--world-size", std::to_string(world_size), "--rank", std::to_string(rank), "--master-port", std::to_string(port),
            "--dist-timeout", "20"};
  }
};

// Trains `steps` steps on 1 rank (2 threads) into single_<steps>/ and on 2 ranks (1 thread each)
// into pair_<steps>/; returns the two final checkpoints.
std::pair<Checkpoint, Checkpoint> OneRankAndTwo(Fixture& f, int steps) {
  f.NextPort();
  const std::string one = "single_" + std::to_string(steps), two = "pair_" + std::to_string(steps);
  const pid_t single = Spawn(f.Train(one, steps, 1, 0), f.dir / "single.log", "2");
  EXPECT_EQ(Wait(single, 300), 0) << ReadFile(f.dir / "single.log");
  const pid_t rank0 = Spawn(f.Train(two, steps, 2, 0), f.dir / "rank0.log", "1");
  const pid_t rank1 = Spawn(f.Train(two, steps, 2, 1), f.dir / "rank1.log", "1");
  EXPECT_EQ(Wait(rank0, 300), 0) << ReadFile(f.dir / "rank0.log");
  EXPECT_EQ(Wait(rank1, 60), 0) << ReadFile(f.dir / "rank1.log");
  EXPECT_EQ(ReadFile(f.dir / "rank1.log").find("train: step 1 "), std::string::npos) << "only rank 0 logs";
  return {LoadCheckpoint(f.dir / one / "latest.ckpt"), LoadCheckpoint(f.dir / two / "latest.ckpt")};
}

// Largest |a - b| over the tensors whose names start with `prefix`, relative to the largest |a|.
std::pair<double, double> Difference(const Checkpoint& a, const Checkpoint& b, const std::string& prefix) {
  double diff = 0, scale = 0;
  int compared = 0;
  for (const auto& [name, tensor] : a.tensors) {
    if (name.rfind(prefix, 0) != 0) continue;
    EXPECT_TRUE(b.tensors.count(name)) << name;
    if (!b.tensors.count(name)) continue;
    diff = std::max(diff, (tensor - b.tensors.at(name)).abs().max().item<double>());
    scale = std::max(scale, tensor.abs().max().item<double>());
    ++compared;
  }
  EXPECT_GT(compared, 10) << prefix;
  return {diff, diff / scale};
}

// The all-reduced gradient of two half batches is the gradient of the whole batch: after one step
// Adam's first moment (0.1 x the gradient) agrees to float rounding, and the weights as closely as
// Adam's first step allows (below). Over more steps Adam's division by the root of its second
// moment magnifies that rounding for parameters whose gradients are near zero, so the weights are
// held to a fraction of one step.
TEST(DistributedTest, TwoRanksOnHalfBatchesEndWithTheWeightsOfOneRankOnWholeBatches) {
  Fixture f;
  auto [one, two] = OneRankAndTwo(f, 1);
  const auto [moment, moment_relative] = Difference(one, two, "adam/");
  const auto [weights, weights_relative] = Difference(one, two, "model/");
  std::printf("after 1 step: gradient moments differ by %.3g (%.3g of the largest), weights by %.3g\n", moment, moment_relative, weights);
  EXPECT_LT(moment_relative, 1e-5);
  // Adam's first update is lr g / (|g| + eps), whose slope in g is at most 1 / eps (at g = 0): a
  // gradient difference dg (the first moment holds (1 - beta1) g) moves a weight by at most
  // lr dg / eps. Where gradients vanish that is far above float rounding of the weights (the 1e-6:
  // a few ulps of a float weight of size ~1). The BLAS's summation order sets dg.
  const double lr = 5e-4, eps = 1e-8, beta1 = 0.9;
  EXPECT_LT(weights, lr * (moment / (1 - beta1)) / eps + 1e-6);
  std::tie(one, two) = OneRankAndTwo(f, 6);
  EXPECT_EQ(two.meta["step"], 6);
  const double after6 = Difference(one, two, "model/").first;
  std::printf("after 6 steps: weights differ by %.3g (the learning rate is 5e-4)\n", after6);
  EXPECT_LT(after6, 1e-4);
  // The logged loss and PSNR are the global batch's on both (the first row, without its seconds).
  auto first_row = [](const std::string& csv) {
    const std::string row = csv.substr(csv.find('\n') + 1, csv.find('\n', csv.find('\n') + 1) - csv.find('\n') - 1);
    return row.substr(0, row.rfind(','));
  };
  EXPECT_EQ(first_row(ReadFile(f.dir / "single_6/train_log.csv")), first_row(ReadFile(f.dir / "pair_6/train_log.csv")));
}

// A run resumed at the step it was asked to stop at trains nothing: it says so instead of
// reporting a PSNR of no batch, exits 0 and leaves its checkpoint as it was.
TEST(DistributedTest, ResumingARunAlreadyAtItsLastStepTrainsNothingAndSaysSo) {
  Fixture f;
  auto args = f.Train("done", 2, 1, 0);
  const auto first = testing::RunCli(args);
  ASSERT_EQ(first.status, 0) << first.err;
  EXPECT_NE(first.out.find("train: steps 0 -> 2,"), std::string::npos) << first.out;
  const std::string before = ReadFile(f.dir / "done/latest.ckpt");
  args.push_back("--resume");
  const auto again = testing::RunCli(args);
  EXPECT_EQ(again.status, 0) << again.err;
  EXPECT_NE(again.out.find("train: no step trained; the run is at step 2 (--steps)"), std::string::npos) << again.out;
  EXPECT_EQ(again.out.find("PSNR"), std::string::npos) << again.out;
  EXPECT_EQ(ReadFile(f.dir / "done/latest.ckpt"), before);
}

TEST(DistributedTest, WhenARankIsKilledTheOtherExitsWithAnErrorLine) {
  Fixture f;
  const pid_t rank0 = Spawn(f.Train("pair", 100000, 2, 0), f.dir / "rank0.log", "1");
  const pid_t rank1 = Spawn(f.Train("pair", 100000, 2, 1), f.dir / "rank1.log", "1");
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(3);
  while (ReadFile(f.dir / "rank0.log").find("train: step 3 ") == std::string::npos && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  kill(rank1, SIGKILL);
  Wait(rank1, 10);
  const auto killed = std::chrono::steady_clock::now();
  const int status = Wait(rank0, 60);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  EXPECT_EQ(status, 1) << ReadFile(f.dir / "rank0.log");
  const std::string log = ReadFile(f.dir / "rank0.log");
  EXPECT_NE(log.find("error: rank 0: lost contact with the other ranks"), std::string::npos) << log;
  std::printf("rank 0 exited %.1f s after rank 1 was killed\n", seconds);
}

}  // namespace
}  // namespace sparsenvs
