// Checkpoint files: they round-trip, damaged ones are refused naming the file, and config fields
// added later read as what older weights were trained with.
#include "pipeline/render/checkpoint.h"

#include <gtest/gtest.h>

#include <cstring>
#include <nlohmann/json.hpp>
#include <string>

#include "io/atomic_file.h"
#include "io/check.h"
#include "tests/model/network_fixtures.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

TEST(CheckpointTest, RoundTripsAndRejectsDamage) {
  testing::TempDir dir;
  NetworkConfig config = fixtures::TinyConfig();
  config.fusion = "mha";
  config.use_class_token = false;
  Network network(config);
  Checkpoint c;
  PutWeights(network, &c);
  c.meta = {{"step", 7}};
  c.tensors["extra/int"] = torch::arange(5, torch::kInt64);
  SaveCheckpoint(c, dir / "a.ckpt");
  const Checkpoint back = LoadCheckpoint(dir / "a.ckpt");
  EXPECT_EQ(back.config.fusion, "mha");
  EXPECT_FALSE(back.config.use_class_token);
  EXPECT_EQ(back.meta["step"], 7);
  EXPECT_EQ(back.origin, (dir / "a.ckpt").string());
  EXPECT_TRUE(torch::equal(back.tensors.at("extra/int"), c.tensors.at("extra/int")));
  Network loaded = NetworkFromCheckpoint(back, "a.ckpt");
  for (const auto& p : network->named_parameters()) EXPECT_TRUE(torch::equal(p.value(), loaded->named_parameters()[p.key()]));

  const std::string bytes = ReadFile(dir / "a.ckpt");
  auto expect_rejected = [&](const std::string& damaged, const std::string& mention) {
    testing::WriteBytes(dir / "bad.ckpt", damaged);
    try {
      LoadCheckpoint(dir / "bad.ckpt");
      ADD_FAILURE() << "accepted: " << mention;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(mention), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("bad.ckpt"), std::string::npos) << e.what();
    }
  };
  expect_rejected("", "bad magic");
  expect_rejected("PK\x03\x04 zip archive from torch::save", "bad magic");
  expect_rejected(bytes.substr(0, bytes.size() - 10), "truncated");
  expect_rejected(bytes.substr(0, 40), "truncated");
  std::string version = bytes;
  const size_t at = version.find("\"version\":1");
  ASSERT_NE(at, std::string::npos);
  version.replace(at, 11, "\"version\":9");
  expect_rejected(version, "version 9");
  // Headers that are JSON but not a checkpoint's: each refused in one Error, before anything is
  // allocated (a tensor of 2^62 floats, a negative extent, a shape whose product overflows).
  auto with_header = [&](const std::string& header) {
    std::string file = bytes.substr(0, 8);
    const uint64_t length = header.size();
    file.append(reinterpret_cast<const char*>(&length), 8);
    file += header;
    file.resize((file.size() + 63) / 64 * 64, ' ');
    return file + std::string(64, '\0');
  };
  uint64_t saved_length = 0;
  std::memcpy(&saved_length, bytes.data() + 8, 8);
  const std::string config_json = nlohmann::json::parse(bytes.substr(16, saved_length))["config"].dump();
  const std::string head =
      R"({"format":"sparsenvs-checkpoint","version":1,"config":)" + config_json + R"(,"tensors":[{"name":"t","dtype":"float32",)";
  expect_rejected(with_header("[1, 2]"), "not a sparsenvs checkpoint");
  // A number beyond double's range is nlohmann's out_of_range, not a parse_error (a fuzzer finding).
  expect_rejected(with_header(R"({"format":"sparsenvs-checkpoint","version":1e999})"), "malformed checkpoint header");
  expect_rejected(with_header(R"({"format":7})"), "not a sparsenvs checkpoint");
  expect_rejected(with_header(R"({"format":"sparsenvs-checkpoint","version":"1"})"), "version \"1\"");
  expect_rejected(with_header(R"({"format":"sparsenvs-checkpoint","version":1,"config":[]})"), "config");
  // A config integer beyond int's range (get<int>() of it is undefined behaviour; a fuzzer finding).
  nlohmann::json huge = nlohmann::json::parse(config_json);
  huge["fusion_layers"] = 1.8e21;
  expect_rejected(with_header(R"({"format":"sparsenvs-checkpoint","version":1,"config":)" + huge.dump() + "}"), "'fusion_layers'");
  huge["fusion_layers"] = 2.5;
  expect_rejected(with_header(R"({"format":"sparsenvs-checkpoint","version":1,"config":)" + huge.dump() + "}"), "out of range");
  expect_rejected(with_header(R"({"format":"sparsenvs-checkpoint","version":1,"config":)" + config_json + R"(,"tensors":5})"), "tensor table");
  expect_rejected(with_header(R"({"format":"sparsenvs-checkpoint","version":1,"config":)" + config_json + R"(,"meta":[],"tensors":[]})"), "meta");
  expect_rejected(with_header(head + R"("shape":[4611686018427387904],"offset":0,"nbytes":0}]})"), "shape and size disagree");
  expect_rejected(with_header(head + R"("shape":[-4,-4],"offset":0,"nbytes":64}]})"), "negative extent");
  expect_rejected(with_header(head + R"("shape":[4294967296,4294967296,16],"offset":0,"nbytes":0}]})"), "shape and size disagree");
  expect_rejected(with_header(head + R"("shape":[4],"offset":-16,"nbytes":16}]})"), "runs past the end");
  expect_rejected(with_header(head + R"("shape":[4],"offset":"0","nbytes":16}]})"), "tensor table");
  // Weights for a different architecture are refused with the parameter's name.
  NetworkConfig other = config;
  other.density_hidden = 12;
  Network wrong(other);
  EXPECT_THROW(GetWeights(back, wrong, "a.ckpt"), Error);
}

// The meta is the file's: a count of the wrong type, negative or beyond 2^53 reads as absent, and a
// lineage's sum stops at 2^62 instead of overflowing (1100 legs of 2^53 steps would pass 2^63).
TEST(CheckpointTest, ProvenanceReadsOnlyCountsOfTheRightTypeAndRange) {
  using nlohmann::json;
  EXPECT_EQ(WeightsProvenance(json{{"step", "6000"}}), "step 0");
  EXPECT_EQ(WeightsProvenance(json::array()), "step 0");
  EXPECT_EQ(WeightsProvenance(json{{"step", 6000}, {"options", {{"init", 5}}}}), "step 6000");
  EXPECT_EQ(WeightsProvenance(json{{"step", 6000}, {"options", {{"init", "runs/a/latest.ckpt"}}}}),
            "step 6000 of a run trained on from latest.ckpt, whose own runs the file does not record");
  EXPECT_EQ(WeightsProvenance(json{{"averaged_from", 3}, {"step", 4}}), "step 4");
  const json legs = json::array({json{{"steps", 1e300}}, json{{"steps", -5}}, json{{"steps", uint64_t{1} << 60}}, json{{"steps", 90}}, 7});
  EXPECT_EQ(WeightsProvenance(json{{"step", 10}, {"legs", legs}}), "step 10; 100 steps over 5 training runs");
  json many = json::array();
  for (int i = 0; i < 1100; ++i) many.push_back({{"steps", int64_t{1} << 53}});
  EXPECT_EQ(WeightsProvenance(json{{"legs", many}}), "step 0; 4611686018427387904 steps over 1101 training runs");
  EXPECT_EQ(PriorLegs(json{{"step", "x"}}, "runs/w.ckpt"), json::parse(R"([{"weights":"w.ckpt","steps":0}])"));
  EXPECT_EQ(PriorLegs(json{{"grown_from", "g.ckpt"}, {"grown_from_step", "9"}, {"legs", 4}}, "w.ckpt"),
            json::parse(R"([{"weights":"w.ckpt","grown_from_step":0}])"));
}

// What the stages read from a checkpoint's meta (the step, seconds, a features file's digest) is
// the fallback when absent and one Error naming the file and the key when of another type or range.
TEST(CheckpointTest, MetaValuesOfTheWrongTypeAreRefusedNamingTheFileAndKey) {
  using nlohmann::json;
  Checkpoint c;
  c.origin = "runs/latest.ckpt";
  c.meta = {{"step", 12}, {"seconds", 3.5}, {"digest", "ab"}, {"legs", json::array({1})}, {"big", 1e12}, {"name", 7}, {"half", 2.5}};
  EXPECT_EQ(MetaValue(c, "step", 0), 12);
  EXPECT_EQ(MetaValue(c, "seconds", 0.0), 3.5);
  EXPECT_EQ(MetaValue(c, "digest", std::string()), "ab");
  EXPECT_EQ(MetaValue(c, "legs", json::array()).size(), 1u);
  EXPECT_EQ(MetaValue(c, "absent", 4), 4);
  for (const char* key : {"big", "name", "half"}) {
    try {
      if (std::string(key) == "name") MetaValue(c, key, std::string());  // a number where a string belongs
      else MetaValue(c, key, 0);                                          // beyond int, or not whole
      ADD_FAILURE() << key << " accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("runs/latest.ckpt: checkpoint meta '" + std::string(key) + "'"), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(MetaValue(c, "step", std::string()), Error);
  EXPECT_THROW(MetaValue(c, "digest", json::array()), Error);
}

TEST(CheckpointTest, ConfigFieldsAddedLaterDefaultToWhatOlderWeightsWereTrainedWith) {
  NetworkConfig config;
  config.composite_background = true;
  nlohmann::json j = ConfigToJson(config);
  EXPECT_TRUE(ConfigFromJson(j, "c").composite_background);
  j.erase("composite_background");
  EXPECT_FALSE(ConfigFromJson(j, "c").composite_background);
  j.erase("fusion_dim");  // a field every checkpoint has had
  testing::ExpectError([&] { ConfigFromJson(j, "c.ckpt"); }, "c.ckpt: network config has no 'fusion_dim'");
  // The committed default weights were trained to composite nothing, and say so.
  int shipped = 0;
  for (const auto& entry : fs::directory_iterator(fs::path(SPARSENVS_SOURCE_DIR) / "examples/weights/default"))
    if (entry.path().extension() == ".ckpt") {
      EXPECT_FALSE(LoadCheckpoint(entry.path()).config.composite_background) << entry.path().filename();
      ++shipped;
    }
  EXPECT_GE(shipped, 1) << "examples/weights/default holds the default checkpoint";
}

}  // namespace
}  // namespace sparsenvs
