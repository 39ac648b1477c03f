// Furniture catalogues: the .properties reader, OBJ/MTL/texture loading from a .sh3f archive built
// here with libzip, and `synth --source furniture` (deterministic, resumable, skips broken models,
// manifest with licences, scenes the trainer reads). One test reads Debian's real catalogues when
// the sweethome3d-furniture package is installed.
#include "pipeline/datagen/furniture.h"

#include <gtest/gtest.h>
#include <zip.h>

#include <sys/resource.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <set>
#include <opencv2/imgcodecs.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/json_file.h"
#include "pipeline/render/training_data.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;
using testing::TempDir;

// A cube of half-size 1 centred at (10, 20, 30), its faces mapped to the whole texture.
constexpr char kBoxObj[] = R"(mtllib box.mtl
v 9 19 29
v 11 19 29
v 11 21 29
v 9 21 29
v 9 19 31
v 11 19 31
v 11 21 31
v 9 21 31
vt 0 0
vt 1 0
vt 1 1
vt 0 1
usemtl painted
f 1/1 2/2 3/3 4/4
f 5/1 8/4 7/3 6/2
f 1/1 5/2 6/3 2/4
f 2/1 6/2 7/3 3/4
f 3/1 7/2 8/3 4/4
f 4/1 8/2 5/3 1/4
)";
constexpr char kBoxMtl[] = "newmtl painted\nKd 0.5 0.5 0.5\nmap_Kd Tex.PNG\n";
// Only a triangle, a material without texture.
constexpr char kTriangleObj[] = "mtllib tri.mtl\nv 0 0 0\nv 2 0 0\nv 0 1 0\nusemtl red\nf 1 2 3\n";
constexpr char kTriangleMtl[] = "newmtl red\nKd 1 0 0\n";

// ISO-8859-1 bytes (the © sign is 0xA9), a \u escape, a continuation line, a rotation.
const std::string kProperties =
    "# test catalogue\n"
    "name=Test catalogue\n"
    "license=CC-BY test \xA9 someone\n"
    "id#1=Test#box\nname#1=Caf\\u00e9 box\ncreator#1=Ann\nmodel#1=/test/box/box.obj\n"
    "id#2=Test#broken\nname#2=Broken\ncreator#2=Bob\nmodel#2=/test/broken/broken.obj\n"
    "id#3=Test#triangle\nname#3 = Tri\\\n    angle\ncreator#3:Cy\nmodel#3=/test/tri/tri.obj\n"
    "modelRotation#3=0 0 1 -1 0 0 0 -1 0\n"
    // Loads fine, but its creator made one of the NeRF-synthetic scenes: never rendered.
    "id#4=Test#hotdog\nname#4=Hot dog\ncreator#4=Erickfree\nmodel#4=/test/box/box.obj\n";

std::string Png(const cv::Mat& bgr) {
  std::vector<uchar> bytes;
  cv::imencode(".png", bgr, bytes);
  return std::string(bytes.begin(), bytes.end());
}

// The texture: 4 x 4, left half red, right half blue (BGR for OpenCV).
cv::Mat BoxTexture() {
  cv::Mat t(4, 4, CV_8UC3, cv::Scalar(0, 0, 255));
  t(cv::Rect(2, 0, 2, 4)).setTo(cv::Scalar(255, 0, 0));
  return t;
}

void WriteZip(const fs::path& path, const std::map<std::string, std::string>& entries) {
  int error = 0;
  zip_t* zip = zip_open(path.c_str(), ZIP_CREATE | ZIP_TRUNCATE, &error);
  ASSERT_NE(zip, nullptr);
  for (const auto& [name, bytes] : entries) {
    zip_source_t* source = zip_source_buffer(zip, bytes.data(), bytes.size(), 0);
    ASSERT_NE(source, nullptr);
    ASSERT_GE(zip_file_add(zip, name.c_str(), source, ZIP_FL_OVERWRITE), 0);
  }
  ASSERT_EQ(zip_close(zip), 0);
}

fs::path WriteCatalogue(const fs::path& dir) {
  const fs::path archive = dir / "Test.sh3f";
  // A larger texture for floors and walls: 64 x 64 green/white stripes.
  cv::Mat stripes(64, 64, CV_8UC3, cv::Scalar(255, 255, 255));
  for (int x = 0; x < 64; x += 8) stripes(cv::Rect(x, 0, 4, 64)).setTo(cv::Scalar(0, 160, 0));
  WriteZip(archive, {{"PluginFurnitureCatalog.properties", kProperties},
                     {"test/box/box.obj", kBoxObj},
                     {"test/box/box.mtl", kBoxMtl},
                     {"test/box/tex.png", Png(BoxTexture())},
                     {"test/box/stripes.png", Png(stripes)},
                     {"test/broken/broken.obj", "this is not an OBJ file\n\x01\x02"},
                     {"test/tri/tri.obj", kTriangleObj},
                     {"test/tri/tri.mtl", kTriangleMtl},
                     {"test/box.png", Png(BoxTexture())}});
  return archive;
}

TEST(Properties, EscapesEncodingAndContinuations) {
  const auto p = ParseProperties(kProperties);
  std::map<std::string, std::string> m(p.begin(), p.end());
  EXPECT_EQ(m["name"], "Test catalogue");
  EXPECT_EQ(m["license"], "CC-BY test \xC2\xA9 someone");  // UTF-8 ©
  EXPECT_EQ(m["name#1"], "Caf\xC3\xA9 box");               // UTF-8 é
  EXPECT_EQ(m["name#3"], "Triangle");
  EXPECT_EQ(m["creator#3"], "Cy");
  EXPECT_EQ(m.count("# test catalogue"), 0u);
}

TEST(Furniture, ReadsCataloguesAndLoadsModels) {
  TempDir dir;
  WriteCatalogue(dir.path());
  const std::vector<FurnitureModel> models = ReadFurnitureCatalogues(dir.path());
  ASSERT_EQ(models.size(), 4u);
  EXPECT_FALSE(IsEvaluationModel(models[0]));
  EXPECT_TRUE(IsEvaluationModel(models[3]));
  EXPECT_EQ(models[0].id, "Test#box");
  EXPECT_EQ(models[0].entry, "test/box/box.obj");
  EXPECT_EQ(models[0].catalogue, "Test catalogue");
  EXPECT_EQ(models[0].creator, "Ann");
  EXPECT_EQ(models[0].licence, "CC-BY test \xC2\xA9 someone");
  EXPECT_TRUE(models[2].rotation.isApprox((Eigen::Matrix3f() << 0, 0, 1, -1, 0, 0, 0, -1, 0).finished()));

  Mesh box = LoadFurnitureModel(models[0]);
  EXPECT_EQ(box.triangles.size(), 12u);
  EXPECT_EQ(box.uvs.size(), box.positions.size());
  const Eigen::AlignedBox3f bounds = box.Bounds();
  EXPECT_TRUE(bounds.min().isApprox(Eigen::Vector3f(9, 19, 29)));
  EXPECT_TRUE(bounds.max().isApprox(Eigen::Vector3f(11, 21, 31)));
  // The material's texture, found despite the MTL's different case: left red, right blue (RGB).
  for (int m : box.triangle_material) EXPECT_EQ(m, box.triangle_material[0]);
  const cv::Mat& texture = box.materials[box.triangle_material[0]].texture;
  ASSERT_FALSE(texture.empty());
  EXPECT_EQ(texture.at<cv::Vec3f>(1, 0), cv::Vec3f(1, 0, 0));
  EXPECT_EQ(texture.at<cv::Vec3f>(1, 3), cv::Vec3f(0, 0, 1));
  box.NormalizeToUnitSphere();
  EXPECT_NEAR(box.Radius(Eigen::Vector3f::Zero()), 1.0, 1e-6);
  EXPECT_NEAR(box.Bounds().max().x(), 1 / std::sqrt(3.f), 1e-6);

  // The catalogue's rotation is applied: x' = z, y' = -x, z' = -y.
  const Mesh triangle = LoadFurnitureModel(models[2]);
  ASSERT_EQ(triangle.triangles.size(), 1u);
  EXPECT_TRUE(triangle.Bounds().min().isApprox(Eigen::Vector3f(0, -2, -1)));
  EXPECT_TRUE(triangle.materials[triangle.triangle_material[0]].texture.empty());
  EXPECT_TRUE(triangle.materials[triangle.triangle_material[0]].diffuse.isApprox(Eigen::Vector3f(1, 0, 0)));

  testing::ExpectError([&] { LoadFurnitureModel(models[1]); }, "test/broken/broken.obj");
  testing::ExpectError([&] { ReadFurnitureCatalogues(dir / "missing"); }, "sweethome3d-furniture");

  // A material file with a texture before any newmtl (the OBJ importer wrote through a null
  // material and crashed: found by the furniture_archive fuzzer) is refused, the model skipped.
  WriteZip(dir / "Bad.sh3f", {{"PluginFurnitureCatalog.properties", "id#1=Bad#tri\nname#1=Tri\ncreator#1=Ann\nmodel#1=/bad/tri.obj\n"},
                              {"bad/tri.obj", kTriangleObj},
                              {"bad/tri.mtl", "# a comment is fine\nmap_Kd tex.png\nnewmtl red\nKd 1 0 0\n"}});
  const std::vector<FurnitureModel> bad = ReadFurnitureCatalogues(dir / "Bad.sh3f");
  ASSERT_EQ(bad.size(), 1u);
  testing::ExpectError([&] { LoadFurnitureModel(bad[0]); }, "bad/tri.mtl: 'map_Kd' before any newmtl");
}

// An archive entry whose header claims far more than the archive holds (a kilobyte file saying
// 900 MB; found by the furniture_archive fuzzer as a timeout) is refused without the reader taking
// the claimed size in memory first. Peak memory is read from the kernel, so this fails on the old
// reader, which zero-filled the claimed size before reading.
TEST(Furniture, AnEntryLongerInItsHeaderThanInTheArchiveIsRefusedWithoutAllocatingIt) {
  TempDir dir;
  const fs::path archive = dir / "Claims.sh3f";
  WriteZip(archive, {{"PluginFurnitureCatalog.properties", "id#1=A#b\nname#1=B\ncreator#1=C\nmodel#1=/b/b.obj\n"}});
  {  // stored, not deflated, so that the sizes in the headers are the only length there is
    int error = 0;
    zip_t* zip = zip_open(archive.c_str(), 0, &error);
    ASSERT_NE(zip, nullptr);
    ASSERT_EQ(zip_set_file_compression(zip, 0, ZIP_CM_STORE, 0), 0);
    ASSERT_EQ(zip_close(zip), 0);
  }
  std::string bytes = ReadFile(archive);
  const uint32_t claimed = 900u << 20;
  auto patch = [&](const char* signature, size_t offset) {
    const size_t at = bytes.find(std::string(signature, 4));
    ASSERT_NE(at, std::string::npos);
    std::memcpy(&bytes[at + offset], &claimed, 4);  // little-endian, as zip is
  };
  patch("PK\x03\x04", 22);  // the local header's uncompressed size
  patch("PK\x01\x02", 24);  // the central directory's
  WriteFileAtomic(archive, bytes);
  rusage before{}, after{};
  getrusage(RUSAGE_SELF, &before);
  testing::ExpectError([&] { ReadFurnitureCatalogues(archive); }, "Claims.sh3f");
  getrusage(RUSAGE_SELF, &after);
  EXPECT_LT(after.ru_maxrss - before.ru_maxrss, 200 * 1024) << "KB of peak memory taken for a claimed 900 MB";
}

TEST(Furniture, ObjectScenesAreDeterministicResumableAndReadable) {
  TempDir dir;
  FurnitureOptions o;
  o.source = WriteCatalogue(dir.path()).string();
  o.count = 5;  // four models: the fifth scene shows the first model of the shuffle again
  o.views = 9;
  o.width = o.height = 40;
  o.jobs = 2;
  o.out = (dir / "a").string();
  const FurnitureReport first = SynthesizeFurniture(o);
  EXPECT_EQ(first.written + first.skipped, 5);
  EXPECT_GE(first.skipped, 2);  // the broken model and the excluded one, one of them twice
  const json manifest = ReadJsonFile(dir / "a" / "manifest.json");
  EXPECT_EQ(manifest["skipped"].size(), static_cast<size_t>(first.skipped));
  std::set<std::string> skipped_ids;
  for (const auto& [scene, why] : manifest["skipped"].items()) {
    skipped_ids.insert(why["id"].get<std::string>());
    const std::string reason = why["reason"];
    EXPECT_NE(reason.find(why["id"] == "Test#broken" ? "broken.obj" : "NeRF-synthetic"), std::string::npos) << reason;
  }
  EXPECT_EQ(skipped_ids, (std::set<std::string>{"Test#broken", "Test#hotdog"}));
  EXPECT_EQ(manifest["distinct_models"], 2);
  EXPECT_EQ(manifest["models"]["Test#box"]["licence"], "CC-BY test \xC2\xA9 someone");
  EXPECT_EQ(manifest["models"]["Test#box"]["creator"], "Ann");

  // Every written scene loads as a Blender scene with 9 views, cameras looking at the origin.
  int scenes = 0;
  for (const json& s : manifest["scenes"]) {
    const TrainingScene scene = LoadTrainingScene(dir / "a" / s["scene"].get<std::string>(), 400);
    EXPECT_EQ(scene.views.size(), 9u);
    for (const TrainingView& v : scene.views) {
      EXPECT_EQ(v.camera.width, 40);
      const Eigen::Vector3d to_origin = (-v.cam_from_world.centre).normalized();
      EXPECT_GT(v.cam_from_world.ViewDirection().dot(to_origin), 0.9999);
      EXPECT_GT(v.cam_from_world.centre.norm(), 2.0);  // outside the unit sphere, at NeRF-synthetic-like radii
    }
    ++scenes;
  }
  EXPECT_EQ(scenes, first.written);

  // The same seed elsewhere: the same bytes.
  o.out = (dir / "b").string();
  SynthesizeFurniture(o);
  auto a = testing::Snapshot(dir / "a"), b = testing::Snapshot(dir / "b");
  a.erase("manifest.json");
  b.erase("manifest.json");
  EXPECT_EQ(a, b);

  // Scenes 2 to 4 alone (--first 2 --count 3): the same files as those of the run from scene 0.
  FurnitureOptions part = o;
  part.first = 2;
  part.count = 3;
  part.out = (dir / "d").string();
  const FurnitureReport some = SynthesizeFurniture(part);
  EXPECT_EQ(some.written + some.skipped, 3);
  auto d = testing::Snapshot(dir / "d");
  d.erase("manifest.json");
  std::map<std::string, std::string> expected;
  for (const auto& [file, bytes] : a)
    for (const char* scene : {"object_0002", "object_0003", "object_0004"})
      if (file.rfind(scene, 0) == 0) expected.emplace(file, bytes);
  EXPECT_FALSE(expected.empty());  // two models are drawn once among scenes 0-3; scene 4 repeats scene 0's
  EXPECT_EQ(d, expected);
  EXPECT_EQ(ReadJsonFile(dir / "d" / "manifest.json")["skipped"].size(), static_cast<size_t>(some.skipped));

  // Interrupted: one scene gone, a staged one left behind. The rerun writes only that one, the same bytes.
  const std::string victim = manifest["scenes"][0]["scene"];
  fs::remove_all(dir / "b" / victim);
  fs::create_directories(dir / "b" / (victim + ".tmp-123-0") / "train");
  const FurnitureReport resumed = SynthesizeFurniture(o);
  EXPECT_EQ(resumed.written, 1);
  EXPECT_EQ(resumed.already_there, 4);  // the other written scenes and the skipped ones
  b = testing::Snapshot(dir / "b");
  b.erase("manifest.json");
  EXPECT_EQ(a, b);

  // A different seed: different renders.
  o.seed = 1;
  o.out = (dir / "c").string();
  SynthesizeFurniture(o);
  auto c = testing::Snapshot(dir / "c");
  c.erase("manifest.json");
  EXPECT_NE(a, c);
}

TEST(Furniture, ForwardScenesHaveBoundsFromTheirDepths) {
  TempDir dir;
  FurnitureOptions o;
  o.source = WriteCatalogue(dir.path()).string();
  o.kind = "forward";
  o.count = 2;
  o.views = 6;
  o.width = 64;
  o.height = 48;
  o.out = (dir / "f").string();
  const FurnitureReport report = SynthesizeFurniture(o);
  EXPECT_EQ(report.written, 2);
  for (int i = 0; i < 2; ++i) {
    const fs::path scene_dir = dir / "f" / ("forward_000" + std::to_string(i));
    const json record = ReadJsonFile(scene_dir / "scene.json");
    EXPECT_GE(record["models"].size(), 1u);
    EXPECT_TRUE(record["floor"].contains("entry") || record["floor"].contains("colour"));
    const TrainingScene scene = LoadTrainingScene(scene_dir, 400);
    ASSERT_EQ(scene.views.size(), 6u);
    for (const TrainingView& v : scene.views) {
      // Cameras near the origin, models 2-6 ahead, the wall at most 8 ahead.
      EXPECT_GT(v.near, 0.1);
      EXPECT_LT(v.near, 6.0);
      EXPECT_GT(v.far, v.near);
      EXPECT_LT(v.far, 8.5);
    }
  }
}

TEST(Furniture, BadOptionsAndSources) {
  FurnitureOptions o;
  o.out = "x";
  EXPECT_THROW(o.Check(), Error);  // --count missing
  o.count = 1;
  o.first = -1;
  EXPECT_THROW(o.Check(), Error);
  o.first = 0;
  o.kind = "sideways";
  EXPECT_THROW(o.Check(), Error);
  o.kind = "object";
  o.background = "plaid";
  EXPECT_THROW(o.Check(), Error);
  TempDir dir;
  testing::WriteBytes(dir / "Bad.sh3f", "not a zip");
  testing::ExpectError([&] { ReadFurnitureCatalogues(dir.path()); }, "Bad.sh3f");
}

TEST(Furniture, CommandLine) {
  TempDir dir;
  const std::string catalogue = WriteCatalogue(dir.path()).string();
  auto run = [](const std::vector<std::string>& args) { return testing::RunCli(args); };
  testing::CliResult r = run({"synth", "--source", "furniture", "--out", (dir / "x").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("--count"), std::string::npos) << r.err;
  r = run({"synth", "--seed", "1", "--count", "3", "--out", (dir / "x").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("--source furniture only"), std::string::npos) << r.err;
  r = run({"synth", "--seed", "1", "--first", "3", "--out", (dir / "x").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("--first applies to --source furniture only"), std::string::npos) << r.err;
  r = run({"synth", "--source", "furniture", "--count", "2", "--first=-1", "--catalogues", catalogue, "--out", (dir / "x").string()});
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("--first must be >= 0"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "x"));
  r = run({"synth", "--source", "furniture", "--count", "2", "--catalogues", (dir / "missing").string(), "--out", (dir / "x").string()});
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("sweethome3d-furniture"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "x" / "manifest.json"));
  r = run({"synth", "--source", "furniture", "--count", "2", "--views", "4", "--width", "32", "--height", "32", "--catalogues", catalogue, "--out",
           (dir / "x").string()});
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("manifest"), std::string::npos) << r.out;
  EXPECT_TRUE(fs::exists(dir / "x" / "manifest.json"));
}

// Debian's catalogues, when installed: nearly all models load.
TEST(Furniture, DebianCataloguesLoad) {
  const fs::path debian = FurnitureOptions().source;
  if (!fs::exists(debian)) GTEST_SKIP() << debian.string() << " is absent (apt install sweethome3d-furniture, or scripts/setup.sh --training)";
  const std::vector<FurnitureModel> models = ReadFurnitureCatalogues(debian);
  EXPECT_GE(models.size(), 800u);
  int loaded = 0, tried = 0;
  for (size_t i = 0; i < models.size(); i += models.size() / 16, ++tried) {
    try {
      const Mesh mesh = LoadFurnitureModel(models[i]);
      loaded += mesh.triangles.size() > 0;
    } catch (const Error& e) {
      std::cout << "skipped " << models[i].id << ": " << e.what() << "\n";
    }
  }
  EXPECT_GE(loaded, tried - 1);
}

}  // namespace
}  // namespace sparsenvs
