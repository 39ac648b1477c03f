// The CLI end to end on generated scenes: help, usage errors, import/export round trips, and bad
// input that must leave a workspace exactly as it was.
#include <gtest/gtest.h>

#include <sstream>

#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <utility>

#include "io/atomic_file.h"
#include "io/npy.h"
#include "pipeline/render/checkpoint.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using testing::RunCli;


// A network small enough to write and read in milliseconds.
NetworkConfig SmallConfig() {
  NetworkConfig config;
  config.enc_channels_1 = 8, config.enc_channels_2 = 8, config.enc_channels_3 = 8, config.enc_channels_4 = 16;
  config.feature_transformer_heads = 2, config.feature_dim = 8, config.fusion_dim = 8, config.fusion_layers = 1;
  config.fusion_heads = 2, config.ray_heads = 2, config.density_hidden = 8, config.color_hidden = 8;
  return config;
}

TEST(CliTest, HelpListsEveryCommandAndEachHasItsOwnHelp) {
  const auto help = RunCli({"help"});
  EXPECT_EQ(help.status, 0);
  for (const char* command : {"import-llff", "import-blender", "import-transforms", "export", "prepare", "downscale", "train", "model-info", "grow", "average"}) {
    EXPECT_NE(help.out.find(command), std::string::npos) << command;
    const auto own = RunCli({command, "--help"});
    EXPECT_EQ(own.status, 0) << command;
    EXPECT_NE(own.out.find("Usage: sparsenvs " + std::string(command)), std::string::npos) << command;
    EXPECT_NE(own.out.find("--"), std::string::npos) << command << " lists its options";
  }
  const auto info = RunCli({"model-info"});
  EXPECT_EQ(info.status, 0) << info.err;
  EXPECT_NE(info.out.find("total per ray"), std::string::npos);
  // The default weights, found from any directory, named by the file actually read.
  EXPECT_EQ(info.out.rfind("checkpoint /", 0), 0u) << info.out.substr(0, 200);
  EXPECT_NE(info.out.find("examples/weights/default/pixels400_schedule.ckpt (step"), std::string::npos) << info.out.substr(0, 200);
  const auto bad_checkpoint = RunCli({"model-info", "--checkpoint", "/nonexistent.ckpt"});
  EXPECT_EQ(bad_checkpoint.status, 1);
  EXPECT_NE(bad_checkpoint.err.find("/nonexistent.ckpt"), std::string::npos);
  const auto bare = RunCli({});  // no command is a usage error that still lists the commands
  EXPECT_EQ(bare.status, 2);
  EXPECT_NE(bare.out.find("run"), std::string::npos);
  const auto version = RunCli({"--version"});
  EXPECT_NE(version.out.find("sparsenvs "), std::string::npos);
  // The binary links Ceres, whose Debian package drags in ATLAS: OpenBLAS must still win sgemm_.
  EXPECT_NE(version.out.find("blas: OpenBLAS"), std::string::npos) << version.out;
  // and run on one thread of its own beside LibTorch's (model/blas.h), unless the user says otherwise.
  if (std::getenv("OPENBLAS_NUM_THREADS") == nullptr) {
    EXPECT_NE(version.out.find(", 1 thread\n"), std::string::npos) << version.out;
  }
}

// The manual page (`help --man`, installed as man1/sparsenvs.1.gz) has a section per command with
// its options, and groff formats it without a warning: help text that would read as a roff request
// (a line starting with '.') or an escape ('\\') is quoted.
TEST(CliTest, TheManualPageHasEveryCommandAndFormatsCleanly) {
  if (!testing::HaveInstalledProgram("groff")) GTEST_SKIP() << "groff is not installed; run bash scripts/setup.sh";
  testing::TempDir dir;
  const auto man = RunCli({"help", "--man"});
  ASSERT_EQ(man.status, 0) << man.err;
  WriteFileAtomic(dir / "sparsenvs.1", man.out);
  const auto text = testing::RunShell("groff -k -man -ww -Tutf8 " + testing::Quote((dir / "sparsenvs.1").string()));
  ASSERT_EQ(text.status, 0) << text.err;
  EXPECT_EQ(text.err, "") << "groff warnings";
  // The commands `help` lists: "  NAME   what it does" between "Commands:" and the blank line.
  const std::string help = RunCli({"help"}).out;
  std::istringstream list(help.substr(help.find("Commands:\n") + 10));
  int commands = 0;
  for (std::string line; std::getline(list, line) && !line.empty(); ++commands) {
    std::string name;
    std::istringstream(line) >> name;
    EXPECT_NE(man.out.find(".SS " + name + "\n"), std::string::npos) << name;
    if (name != "help" && name != "version") {
      EXPECT_NE(text.out.find("Usage: sparsenvs " + name + " "), std::string::npos) << name;
    }
  }
  EXPECT_GT(commands, 20);
  // Options stay as typed: a hyphen-minus, not a typographic hyphen.
  EXPECT_NE(text.out.find("--workspace"), std::string::npos);
}

// Every command's --help opens with a usage line naming its required flags and gives an example
// line that runs that command with each of them.
TEST(CliTest, EveryHelpNamesItsRequiredFlagsAndAnExampleThatGivesThem) {
  const auto help = RunCli({"help"});
  ASSERT_EQ(help.status, 0);
  std::istringstream table(help.out.substr(help.out.find("Commands:\n") + 10));
  int commands = 0;
  for (std::string line; std::getline(table, line) && line.rfind("  ", 0) == 0;) {
    const std::string name = line.substr(2, line.find(' ', 2) - 2);
    if (name == "help" || name == "version") continue;
    ++commands;
    const auto own = RunCli({name, "--help"});
    ASSERT_EQ(own.status, 0) << name;
    const std::string usage = own.out.substr(0, own.out.find('\n'));
    EXPECT_EQ(usage.rfind("Usage: sparsenvs " + name + " ", 0), 0u) << usage;
    const size_t at = own.out.find("\nExample: sparsenvs " + name + " ");
    ASSERT_NE(at, std::string::npos) << name << " gives no example";
    const std::string example = own.out.substr(at + 10, own.out.find('\n', at + 1) - at - 10);
    std::istringstream words(usage);
    int required = 0;
    for (std::string word; words >> word;) {
      if (word.rfind("--", 0) != 0) continue;
      ++required;
      EXPECT_NE((example + " ").find(" " + word + " "), std::string::npos) << name << ": the example leaves out " << word;
    }
    // A command on a workspace requires it (run alone creates one where told, and requires it too).
    if (own.out.find("--workspace arg") != std::string::npos) {
      EXPECT_GT(required, 0) << name;
    }
  }
  EXPECT_GE(commands, 23);
}

TEST(CliTest, UsageErrorsExitWithTwoAndOneLine) {
  for (const std::vector<std::string>& args : std::vector<std::vector<std::string>>{
           {"no-such-command"}, {"import-llff", "--scene", "x"}, {"import-llff", "--bogus", "1"},
           {"import-llff", "--scene", "x", "--workspace", "w", "--factor", "0"},
           {"export", "--workspace", "w", "--format", "ply"}}) {
    const auto r = RunCli(args);
    EXPECT_EQ(r.status, 2) << args[0] << " " << r.err;
    EXPECT_EQ(testing::LineCount(r.err), 1) << r.err;
  }
  // --surface-samples 0 alone gives the weights' own samples: the options pass, and what fails is
  // the missing scene (exit 1, a runtime error), not the default --surface-context.
  for (const char* command : {"eval-llff", "eval-blender"}) {
    const auto r = RunCli({command, "--scene", "/nonexistent-scene", "--surface-samples", "0"});
    EXPECT_EQ(r.status, 1) << command << " " << r.err;
    EXPECT_EQ(r.err.find("surface"), std::string::npos) << r.err;
  }
}

TEST(CliTest, GrowWritesTheWiderNetworkAndRefusesToShrinkOne) {
  testing::TempDir dir;
  const NetworkConfig config = SmallConfig();
  Network network(config);
  Checkpoint c;
  c.config = config;
  PutWeights(network, &c);
  c.meta = {{"step", 12}};
  SaveCheckpoint(c, dir / "small.ckpt");
  const std::string small = (dir / "small.ckpt").string(), grown = (dir / "grown.ckpt").string();
  const auto ok =
      RunCli({"grow", "--checkpoint", small, "--out", grown, "--density-hidden", "16", "--fusion-layers", "2", "--enc-channels-2", "12"});
  ASSERT_EQ(ok.status, 0) << ok.err;
  const Checkpoint back = LoadCheckpoint(grown);
  EXPECT_EQ(back.config.density_hidden, 16);
  EXPECT_EQ(back.config.fusion_layers, 2);
  EXPECT_EQ(back.config.color_hidden, 8);  // 0: kept
  EXPECT_EQ(back.meta.value("grown_from_step", 0), 12);
  EXPECT_EQ(back.tensors.at("model/density_mlp.0.weight").size(0), 16);
  EXPECT_EQ(back.config.enc_channels_2, 12);
  EXPECT_EQ(back.tensors.at("model/feature_net.down1.conv2.weight").size(0), 12);

  const auto shrink = RunCli({"grow", "--checkpoint", small, "--out", (dir / "no.ckpt").string(), "--color-hidden", "4"});
  EXPECT_EQ(shrink.status, 1);
  EXPECT_EQ(testing::LineCount(shrink.err), 1) << shrink.err;
  EXPECT_NE(shrink.err.find("small.ckpt: color_hidden 8 cannot shrink to 4"), std::string::npos) << shrink.err;
  EXPECT_FALSE(fs::exists(dir / "no.ckpt"));

  // "color" is the flags' spelling; the "colour" ones they had before are aliases of them.
  for (const auto& [width, pixels] : {std::pair<const char*, const char*>{"--color-hidden", "--pixel-colors"}, {"--colour-hidden", "--pixel-colours"}}) {
    const std::string out = (dir / (std::string(width).substr(2) + ".ckpt")).string();
    const auto spelt = RunCli({"grow", "--checkpoint", small, "--out", out, width, "12", pixels});
    ASSERT_EQ(spelt.status, 0) << width << ": " << spelt.err;
    const Checkpoint wider = LoadCheckpoint(out);
    EXPECT_EQ(wider.config.color_hidden, 12) << width;
    EXPECT_TRUE(wider.config.pixel_colours) << pixels;
  }
  const auto plain = RunCli({"grow", "--checkpoint", small, "--out", (dir / "plain.ckpt").string(), "--density-hidden", "12"});
  ASSERT_EQ(plain.status, 0) << plain.err;
  EXPECT_EQ(LoadCheckpoint(dir / "plain.ckpt").config.color_hidden, 8) << "an alias left out must not reset the flag";
  EXPECT_FALSE(LoadCheckpoint(dir / "plain.ckpt").config.pixel_colours);
}

TEST(CliTest, AverageWritesTheMeanOfTheWeightsAndRefusesOtherNetworks) {
  testing::TempDir dir;
  const NetworkConfig config = SmallConfig();
  auto write = [&](const NetworkConfig& c, int seed, const std::string& name) {
    torch::manual_seed(seed);
    Network network(c);
    Checkpoint checkpoint;
    PutWeights(network, &checkpoint);
    SaveCheckpoint(checkpoint, dir / name);
    return (dir / name).string();
  };
  const std::string a = write(config, 1, "a.ckpt"), b = write(config, 2, "b.ckpt"), mean = (dir / "mean.ckpt").string();
  const auto ok = RunCli({"average", "--checkpoint", a, b, "--weights", "3", "1", "--out", mean});
  ASSERT_EQ(ok.status, 0) << ok.err;
  const Checkpoint back = LoadCheckpoint(mean), first = LoadCheckpoint(a), second = LoadCheckpoint(b);
  const std::string w = "model/density_mlp.0.weight";
  const torch::Tensor expected = ((3.0 * first.tensors.at(w).to(torch::kDouble) + second.tensors.at(w).to(torch::kDouble)) / 4.0).to(torch::kFloat);
  EXPECT_TRUE(torch::equal(back.tensors.at(w), expected));
  EXPECT_EQ(back.meta["averaged_from"][0]["file"], a);

  NetworkConfig wider = config;
  wider.color_hidden = 12;
  const std::string c = write(wider, 3, "c.ckpt");
  const auto refused = RunCli({"average", "--checkpoint", a, c, "--out", (dir / "no.ckpt").string()});
  EXPECT_EQ(refused.status, 1);
  EXPECT_EQ(testing::LineCount(refused.err), 1) << refused.err;
  EXPECT_NE(refused.err.find("c.ckpt: network config 'color_hidden' is 12"), std::string::npos) << refused.err;
  EXPECT_FALSE(fs::exists(dir / "no.ckpt"));
  EXPECT_EQ(RunCli({"average", "--checkpoint", a, "--out", (dir / "no.ckpt").string()}).status, 2);
  EXPECT_EQ(RunCli({"average", "--checkpoint", a, b, "--weights", "1", "--out", (dir / "no.ckpt").string()}).status, 2);
  EXPECT_FALSE(fs::exists(dir / "no.ckpt"));
}

TEST(CliTest, ImportLlffThenExportReproducesPosesBoundsByteForByte) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 10, 320, 240, 4);
  const auto ws = dir / "ws";
  auto r = RunCli({"import-llff", "--scene", (dir / "scene").string(), "--workspace", ws.string(), "--factor", "4"});
  ASSERT_EQ(r.status, 0) << r.err;
  r = RunCli({"export", "--workspace", ws.string(), "--format", "llff"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(ReadFile(ws / "export/llff/poses_bounds.npy"), ReadFile(dir / "scene/poses_bounds.npy"));
  EXPECT_EQ(ReadFile(ws / "export/llff/images_4/img_003.png"), ReadFile(dir / "scene/images_4/img_003.png"));
  EXPECT_EQ(ReadFile(ws / "scene/poses_bounds.npy"), ReadFile(dir / "scene/poses_bounds.npy"));
  for (const char* format : {"colmap-txt", "colmap-bin", "transforms"}) {
    r = RunCli({"export", "--workspace", ws.string(), "--format", format});
    EXPECT_EQ(r.status, 0) << format << ": " << r.err;
  }
  EXPECT_TRUE(fs::exists(ws / "export/colmap-bin/sparse/0/images.bin"));
  EXPECT_EQ(ReadFile(ws / "export/colmap-bin/images/img_003.png"), ReadFile(dir / "scene/images_4/img_003.png"));
  const std::string manifest = ReadFile(ws / "manifest.json");
  for (const char* stage : {"\"import\"", "\"export-llff\"", "\"export-transforms\""})
    EXPECT_NE(manifest.find(stage), std::string::npos) << stage;
}

// Runs a command that must fail: exit 1, one line naming `culprit`, and the workspace untouched.
void ExpectCleanFailure(const std::vector<std::string>& args, const fs::path& ws, const std::string& culprit) {
  const auto before = testing::Snapshot(ws);
  const auto r = RunCli(args);
  EXPECT_EQ(r.status, 1) << r.err;
  EXPECT_EQ(testing::LineCount(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(culprit), std::string::npos) << r.err;
  EXPECT_EQ(testing::Snapshot(ws), before) << "the workspace changed after: " << r.err;
}

TEST(CliTest, BadInputLeavesTheWorkspaceAsItWas) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "good", 4, 64, 48, 1);
  const auto ws = dir / "ws";
  ASSERT_EQ(RunCli({"import-llff", "--scene", (dir / "good").string(), "--workspace", ws.string(), "--factor", "1"}).status, 0);
  const std::string ws_arg = ws.string();

  // A scene with a truncated image (the last one, so that earlier ones would already be copied).
  testing::WriteSyntheticLlffScene(dir / "bad image", 4, 64, 48, 1, 7);
  const std::string png = ReadFile(dir / "bad image/images/img_003.png");
  testing::WriteBytes(dir / "bad image/images/img_003.png", png.substr(0, png.size() / 2));
  ExpectCleanFailure({"import-llff", "--scene", (dir / "bad image").string(), "--workspace", ws_arg, "--factor", "1"}, ws, "img_003.png");

  // A poses_bounds.npy with a NaN and one with a wrong shape.
  testing::WriteSyntheticLlffScene(dir / "nan", 4, 64, 48, 1, 8);
  NpyArray a = ReadNpy(dir / "nan/poses_bounds.npy");
  a.data[17 * 2 + 7] = std::nan("");
  WriteNpy(dir / "nan/poses_bounds.npy", a);
  ExpectCleanFailure({"import-llff", "--scene", (dir / "nan").string(), "--workspace", ws_arg, "--factor", "1"}, ws, "poses_bounds.npy");
  a.data[17 * 2 + 7] = 0;
  a.shape = {68};
  WriteNpy(dir / "nan/poses_bounds.npy", a);
  ExpectCleanFailure({"import-llff", "--scene", (dir / "nan").string(), "--workspace", ws_arg, "--factor", "1"}, ws, "(N, 17)");

  // Truncated and malformed transforms files; a Blender folder without transforms.
  testing::WriteBytes(dir / "t.json", "{\"frames\": [");
  ExpectCleanFailure({"import-transforms", "--file", (dir / "t.json").string(), "--workspace", ws_arg}, ws, "t.json");
  testing::WriteBytes(dir / "t.json", "{\"fl_x\": 10}");
  ExpectCleanFailure({"import-transforms", "--file", (dir / "t.json").string(), "--workspace", ws_arg}, ws, "frames");
  ExpectCleanFailure({"import-blender", "--scene", (dir / "good").string(), "--workspace", ws_arg}, ws, "transforms_train.json");
  ExpectCleanFailure({"import-llff", "--scene", (dir / "missing").string(), "--workspace", ws_arg}, ws, "missing");

  // A corrupt manifest is reported, not overwritten.
  const std::string manifest = ReadFile(ws / "manifest.json");
  testing::WriteBytes(ws / "manifest.json", manifest.substr(0, 40));
  ExpectCleanFailure({"import-llff", "--scene", (dir / "good").string(), "--workspace", ws_arg, "--factor", "1"}, ws, "manifest.json");
  testing::WriteBytes(ws / "manifest.json", manifest);
}

TEST(CliTest, OneWriterPerWorkspaceAndLeftoversOfAKilledRunAreCleared) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 4, 64, 48, 1);
  const auto ws = dir / "ws";
  const std::vector<std::string> import = {"import-llff", "--scene", (dir / "scene").string(), "--workspace", ws.string(), "--factor", "1"};
  ASSERT_EQ(RunCli(import).status, 0);
  EXPECT_FALSE(fs::exists(ws / ".sparsenvs.lock")) << "the lock goes with the process";

  // A live holder (this test's own pid): refused, nothing changed.
  testing::WriteBytes(ws / ".sparsenvs.lock", std::to_string(::getpid()) + "\n");
  const auto before = testing::Snapshot(ws);
  const auto busy = RunCli({"export", "--workspace", ws.string(), "--format", "llff"});
  EXPECT_EQ(busy.status, 1);
  EXPECT_NE(busy.err.find("is busy"), std::string::npos) << busy.err;
  EXPECT_NE(busy.err.find(std::to_string(::getpid())), std::string::npos) << busy.err;
  EXPECT_EQ(testing::LineCount(busy.err), 1);
  EXPECT_EQ(testing::Snapshot(ws), before);

  // A dead holder: a child that has exited. Its lock is stale and taken over; what a killed run
  // left (a staged folder, a temporary file, a folder moved aside by a swap) is cleared or restored.
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  ::waitpid(child, nullptr, 0);
  testing::WriteBytes(ws / ".sparsenvs.lock", std::to_string(child) + "\n");
  testing::WriteBytes(ws / "renders.tmp-99999-0/views/a.png", "half");
  testing::WriteBytes(ws / "scene/cameras.json.tmp-99999-1", "half");
  fs::rename(ws / "scene", ws / "scene.old.tmp-99999-2");
  const auto stale = RunCli({"export", "--workspace", ws.string(), "--format", "llff"});
  EXPECT_EQ(stale.status, 0) << stale.err;
  EXPECT_NE(stale.err.find("stale lock"), std::string::npos) << stale.err;
  EXPECT_TRUE(fs::exists(ws / "scene/cameras.json"));
  EXPECT_FALSE(fs::exists(ws / "scene/cameras.json.tmp-99999-1"));
  EXPECT_FALSE(fs::exists(ws / "renders.tmp-99999-0"));
  EXPECT_FALSE(fs::exists(ws / "scene.old.tmp-99999-2"));
  EXPECT_FALSE(fs::exists(ws / ".sparsenvs.lock"));
}

TEST(CliTest, RefusesFoldersThatAreNotWorkspaces) {
  testing::TempDir dir;
  testing::WriteSyntheticLlffScene(dir / "scene", 3, 64, 48, 1);
  testing::WriteBytes(dir / "photos/holiday.jpg", "precious");
  ExpectCleanFailure({"import-llff", "--scene", (dir / "scene").string(), "--workspace", (dir / "photos").string(), "--factor", "1"},
                     dir / "photos", "not a sparsenvs workspace");
  ExpectCleanFailure({"export", "--workspace", (dir / "photos").string(), "--format", "llff"}, dir / "photos", "not a sparsenvs workspace");
  // A workspace that does not exist: the command says what is missing and leaves no folder behind.
  const auto missing = RunCli({"export", "--workspace", (dir / "nowhere").string(), "--format", "llff"});
  EXPECT_EQ(missing.status, 1);
  EXPECT_NE(missing.err.find("no scene"), std::string::npos) << missing.err;
  EXPECT_FALSE(fs::exists(dir / "nowhere"));
}

}  // namespace
}  // namespace sparsenvs
