// A generated corpus of bad input (several hundred cases, built here deterministically) sent
// through the real commands. For every case: no crash (exit 0 or 1, never a signal or an abort),
// and where the command refuses, one stderr line that names the file at fault, with the workspace
// it was pointed at left byte for byte as it was. Cases are of three kinds: must be refused, must
// be accepted (unusual but valid: 16-bit, grey, alpha, spaces and non-ASCII in names), and may go
// either way (a flipped bit that still decodes is a different image, not an error).
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "io/atomic_file.h"
#include "io/colmap_model.h"
#include "io/npy.h"
#include "io/workspace.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

enum class Expect { kRefused, kAccepted, kEither };

struct Tally {
  int cases = 0, refused = 0, accepted = 0, crashes = 0, unclear = 0, corrupted = 0;
};
Tally& Totals() {
  static Tally tally;
  return tally;
}

// Prints the corpus totals once every test has run (the figures the robustness note reports).
class ReportTotals : public ::testing::Environment {
 public:
  void TearDown() override {
    const Tally& t = Totals();
    if (t.cases == 0) return;  // the binary ran other files' tests only
    std::printf("bad-input corpus: %d cases (%d refused, %d accepted): %d crashes, %d unclear errors, %d corrupted workspaces\n", t.cases,
                t.refused, t.accepted, t.crashes, t.unclear, t.corrupted);
  }
};
const auto* const kReport = ::testing::AddGlobalTestEnvironment(new ReportTotals);

std::string replace_first(std::string s, const std::string& from, const std::string& to) {
  const size_t at = s.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return at == std::string::npos ? s : s.replace(at, from.size(), to);
}


// Runs one case against `ws` (a workspace or any folder the command must not damage).
void RunCase(const std::string& label, const std::vector<std::string>& args, const fs::path& ws, const std::string& culprit, Expect expect) {
  Tally& t = Totals();
  const auto before = testing::Snapshot(ws);
  const testing::CliResult r = testing::RunCli(args);
  ++t.cases;
  if (r.status != 0 && r.status != 1) {
    ++t.crashes;
    ADD_FAILURE() << label << ": exit status " << r.status << "\n" << r.err;
    return;
  }
  if (r.status == 0) {
    ++t.accepted;
    if (expect == Expect::kRefused) ADD_FAILURE() << label << ": accepted, expected a refusal naming " << culprit << "\n" << r.out;
    return;
  }
  ++t.refused;
  if (expect == Expect::kAccepted) ADD_FAILURE() << label << ": refused: " << r.err;
  if (testing::LineCount(r.err) != 1 || r.err.find(culprit) == std::string::npos) {
    ++t.unclear;
    ADD_FAILURE() << label << ": expected one line naming " << culprit << ", got:\n" << r.err;
  }
  if (testing::Snapshot(ws) != before) {
    ++t.corrupted;
    ADD_FAILURE() << label << ": the workspace changed; " << r.err;
  }
}

// Deterministic byte mutations.
std::string FlipBit(std::string bytes, size_t bit) {
  bytes[bit / 8 % bytes.size()] ^= static_cast<char>(1 << (bit % 8));
  return bytes;
}

uint32_t Crc32(const std::string& bytes) {  // PNG's CRC (ISO 3309), written out from its definition
  uint32_t crc = 0xffffffffu;
  for (unsigned char c : bytes) {
    crc ^= c;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

std::string Be32(uint32_t v) { return {static_cast<char>(v >> 24), static_cast<char>(v >> 16), static_cast<char>(v >> 8), static_cast<char>(v)}; }

// A PNG whose header (with a valid CRC) claims width x height, followed by a few bytes of data.
std::string PngClaiming(uint32_t width, uint32_t height) {
  const std::string ihdr = "IHDR" + Be32(width) + Be32(height) + std::string("\x08\x02\x00\x00\x00", 5);
  const std::string idat = "IDAT" + std::string("\x78\x9c\x63\x00\x00\x00\x01\x00\x01", 9);
  return std::string("\x89PNG\r\n\x1a\n", 8) + Be32(13) + ihdr + Be32(Crc32(ihdr)) + Be32(9) + idat + Be32(Crc32(idat)) + Be32(0) + "IEND" +
         Be32(Crc32("IEND"));
}

// A JPEG with its frame header's height and width replaced.
std::string JpegClaiming(std::string jpeg, uint16_t width, uint16_t height) {
  for (size_t i = 2; i + 9 < jpeg.size(); ++i)
    if (static_cast<unsigned char>(jpeg[i]) == 0xff && static_cast<unsigned char>(jpeg[i + 1]) == 0xc0) {
      jpeg[i + 5] = static_cast<char>(height >> 8), jpeg[i + 6] = static_cast<char>(height);
      jpeg[i + 7] = static_cast<char>(width >> 8), jpeg[i + 8] = static_cast<char>(width);
      return jpeg;
    }
  ADD_FAILURE() << "no SOF0 marker";
  return jpeg;
}

std::string Encode(const cv::Mat& image, const std::string& ext, std::vector<int> params = {}) {
  std::vector<uint8_t> buffer;
  EXPECT_TRUE(cv::imencode(ext, image, buffer, params));
  return std::string(buffer.begin(), buffer.end());
}

cv::Mat SmoothImage(int width, int height, int type, uint64_t seed) {
  cv::Mat image(height, width, type);
  cv::RNG rng(seed);
  rng.fill(image, cv::RNG::UNIFORM, 0, type == CV_16UC3 || type == CV_16UC1 ? 65535 : 255);
  cv::GaussianBlur(image, image, cv::Size(5, 5), 1.5);
  return image;
}

// ---- one LLFF scene folder with a good workspace imported from it

struct LlffFixture {
  testing::TempDir dir;
  fs::path good, ws;
  LlffFixture() {
    good = dir / "good";
    testing::WriteSyntheticLlffScene(good, 3, 64, 48, 1);
    ws = dir / "ws";
    const auto r = testing::RunCli({"import-llff", "--scene", good.string(), "--workspace", ws.string(), "--factor", "1"});
    EXPECT_EQ(r.status, 0) << r.err;
  }
  // A copy of the good scene with its third image replaced by `bytes` under `name`.
  fs::path SceneWithImage(const std::string& label, const std::string& name, const std::string& bytes) {
    const fs::path scene = dir / ("case_" + label);
    fs::create_directories(scene / "images");
    fs::copy_file(good / "poses_bounds.npy", scene / "poses_bounds.npy");
    fs::copy_file(good / "images/img_000.png", scene / "images/img_000.png");
    fs::copy_file(good / "images/img_001.png", scene / "images/img_001.png");
    testing::WriteBytes(scene / "images" / name, bytes);
    return scene;
  }
  void Import(const std::string& label, const fs::path& scene, const std::string& culprit, Expect expect) {
    RunCase(label, {"import-llff", "--scene", scene.string(), "--workspace", ws.string(), "--factor", "1"}, ws, culprit, expect);
  }
};

TEST(BadInputCorpusTest, Images) {
  LlffFixture f;
  const cv::Mat bgr = SmoothImage(64, 48, CV_8UC3, 3);
  const std::string png = Encode(bgr, ".png"), jpeg = Encode(bgr, ".jpg", {cv::IMWRITE_JPEG_QUALITY, 90});
  int n = 0;
  auto image_case = [&](const std::string& what, const std::string& name, const std::string& bytes, Expect expect) {
    const std::string label = "image " + std::to_string(n++) + " (" + what + ")";
    f.Import(label, f.SceneWithImage(std::to_string(n), name, bytes), name, expect);
  };
  // Truncations: at 12 lengths from the first byte to all but the last two.
  for (int k = 0; k < 10; ++k) {
    image_case("truncated PNG", "img_002.png", png.substr(0, png.size() * k / 10), Expect::kRefused);
    image_case("truncated JPEG", "img_002.jpg", jpeg.substr(0, std::max<size_t>(1, jpeg.size() * k / 10)), Expect::kRefused);
  }
  image_case("JPEG without its end marker", "img_002.jpg", jpeg.substr(0, jpeg.size() - 2), Expect::kRefused);
  // Single flipped bits, spread over the file: refused or read as some other valid image.
  for (int k = 0; k < 16; ++k) {
    image_case("bit-flipped PNG", "img_002.png", FlipBit(png, 1777u * k + 13), Expect::kEither);
    image_case("bit-flipped JPEG", "img_002.jpg", FlipBit(jpeg, 2231u * k + 7), Expect::kEither);
  }
  image_case("zero-byte PNG", "img_002.png", "", Expect::kRefused);
  image_case("zero-byte JPEG", "img_002.jpg", "", Expect::kRefused);
  image_case("text named .png", "img_002.png", "hello, I am not an image\n", Expect::kRefused);
  image_case("PNG signature only", "img_002.png", png.substr(0, 8), Expect::kRefused);
  // Headers that claim huge images: refused from the header, before anything is allocated.
  image_case("PNG claiming 200000 x 200000", "img_002.png", PngClaiming(200000, 200000), Expect::kRefused);
  image_case("PNG claiming 4e9 x 4e9", "img_002.png", PngClaiming(4000000000u, 4000000000u), Expect::kRefused);
  image_case("PNG claiming 0 x 0", "img_002.png", PngClaiming(0, 0), Expect::kRefused);
  image_case("JPEG claiming 65000 x 65000", "img_002.jpg", JpegClaiming(jpeg, 65000, 65000), Expect::kRefused);
  image_case("JPEG claiming 30000 x 20000", "img_002.jpg", JpegClaiming(jpeg, 30000, 20000), Expect::kRefused);
  image_case("JPEG claiming 0 x 0", "img_002.jpg", JpegClaiming(jpeg, 0, 0), Expect::kRefused);
  // Valid but unusual: accepted as documented (16-bit scaled, grey replicated, alpha composited).
  image_case("16-bit RGB PNG", "img_002.png", Encode(SmoothImage(64, 48, CV_16UC3, 4), ".png"), Expect::kAccepted);
  image_case("16-bit grey PNG", "img_002.png", Encode(SmoothImage(64, 48, CV_16UC1, 5), ".png"), Expect::kAccepted);
  image_case("8-bit grey PNG", "img_002.png", Encode(SmoothImage(64, 48, CV_8UC1, 6), ".png"), Expect::kAccepted);
  image_case("grey JPEG", "img_002.jpg", Encode(SmoothImage(64, 48, CV_8UC1, 7), ".jpg"), Expect::kAccepted);
  image_case("RGBA PNG", "img_002.png", Encode(SmoothImage(64, 48, CV_8UC4, 8), ".png"), Expect::kAccepted);
  image_case("PNG named .jpg", "img_002.jpg", png, Expect::kAccepted);
  image_case("progressive JPEG", "img_002.jpg", Encode(bgr, ".jpg", {cv::IMWRITE_JPEG_PROGRESSIVE, 1}), Expect::kAccepted);
  // An image of another size than poses_bounds.npy's hwf says: refused, naming it.
  image_case("image of another size", "img_002.png", Encode(SmoothImage(80, 48, CV_8UC3, 9), ".png"), Expect::kRefused);
  // Names with spaces and non-ASCII characters, in the scene and the workspace paths.
  const fs::path odd = f.dir / "scène avec des espaces";
  fs::create_directories(odd / "images");
  fs::copy_file(f.good / "poses_bounds.npy", odd / "poses_bounds.npy");
  for (const char* name : {"img 000.png", "img_001 (copie).png", "img_002_ß.png"})
    testing::WriteBytes(odd / "images" / name, Encode(SmoothImage(64, 48, CV_8UC3, n++), ".png"));
  RunCase("spaces and non-ASCII", {"import-llff", "--scene", odd.string(), "--workspace", (f.dir / "espace de travail é").string(), "--factor", "1"},
          f.dir / "unused", "", Expect::kAccepted);
  EXPECT_TRUE(fs::exists(f.dir / "espace de travail é/images/img_002_ß.png"));
}

// ---- poses_bounds.npy

std::string NpyBytes(const std::string& header_dict, const std::string& data, char major = 1) {
  std::string header = header_dict;
  const size_t prefix = major == 1 ? 10 : 12;
  while ((prefix + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::string out = std::string("\x93NUMPY", 6) + major + '\0';
  if (major == 1) out += std::string{static_cast<char>(header.size() & 0xff), static_cast<char>(header.size() >> 8)};
  else out += std::string{static_cast<char>(header.size() & 0xff), static_cast<char>(header.size() >> 8), 0, 0};
  return out + header + data;
}

std::string DoublesBytes(const std::vector<double>& values) {
  return std::string(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(double));
}

TEST(BadInputCorpusTest, PosesBoundsNpy) {
  LlffFixture f;
  const NpyArray good = ReadNpy(f.good / "poses_bounds.npy");
  const std::string good_bytes = ReadFile(f.good / "poses_bounds.npy");
  const std::string data = DoublesBytes(good.data);
  int n = 0;
  auto npy_case = [&](const std::string& what, const std::string& bytes, Expect expect) {
    const fs::path scene = f.SceneWithImage("npy" + std::to_string(n), "img_002.png", ReadFile(f.good / "images/img_002.png"));
    testing::WriteBytes(scene / "poses_bounds.npy", bytes);
    f.Import("npy " + std::to_string(n++) + " (" + what + ")", scene, "poses_bounds.npy", expect);
  };
  const std::string dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (3, 17), }";
  npy_case("the good file, rebuilt", NpyBytes(dict, data), Expect::kAccepted);
  npy_case("version 2 header", NpyBytes(dict, data, 2), Expect::kAccepted);
  npy_case("empty file", "", Expect::kRefused);
  npy_case("wrong magic", "\x93NUMPZ" + good_bytes.substr(6), Expect::kRefused);
  npy_case("version 9", NpyBytes(dict, data, 9), Expect::kRefused);
  for (size_t cut : {3, 7, 9, 20, 60, 127})
    npy_case("truncated header at " + std::to_string(cut), good_bytes.substr(0, cut), Expect::kRefused);
  for (size_t drop : {1, 8, 100, 136, 400}) npy_case("data short by " + std::to_string(drop), good_bytes.substr(0, good_bytes.size() - drop), Expect::kRefused);
  npy_case("trailing bytes", good_bytes + "extra", Expect::kRefused);
  npy_case("header length past the end", std::string("\x93NUMPY\x01\x00\xff\xff", 10) + "{", Expect::kRefused);
  for (const std::string& bad_dict :
       {std::string("{'descr': '<f8', 'fortran_order': False, 'shape': (3, 17)"), std::string("not a dict at all"),
        std::string("{'descr': '<f8', 'shape': (3, 17), }"), std::string("{'fortran_order': False, 'shape': (3, 17), }"),
        std::string("{'descr': '<f8', 'fortran_order': False, }"), std::string("{'descr': '<f8', 'fortran_order': False, 'shape': (3, -17), }"),
        std::string("{'descr': '<f8', 'fortran_order': False, 'shape': (3, 17, 1), }"),
        std::string("{'descr': '<f8', 'fortran_order': False, 'shape': (51,), }"), std::string("{'descr': '<f8', 'fortran_order': False, 'shape': (), }"),
        std::string("{'descr': '<f8', 'fortran_order': False, 'shape': (3, 15), }"),
        std::string("{'descr': '<f8', 'fortran_order': False, 'shape': (0, 17), }"),
        std::string("{'descr': '<f8', 'fortran_order': False, 'shape': (4, 17), }"),
        std::string("{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999, 17), }"),
        std::string("{'descr': '<i8', 'fortran_order': False, 'shape': (3, 17), }"), std::string("{'descr': '|u1', 'fortran_order': False, 'shape': (3, 17), }"),
        std::string("{'descr': '<c16', 'fortran_order': False, 'shape': (3, 17), }"), std::string("{'descr': 'O', 'fortran_order': False, 'shape': (3, 17), }"),
        std::string("{'descr': '<f8', 'fortran_order': True, 'shape': (3, 17), }"), std::string("{'descr': '<f8', 'fortran_order': maybe, 'shape': (3, 17), }")})
    npy_case("header " + bad_dict, NpyBytes(bad_dict, data), Expect::kRefused);
  // float32 and big-endian float64 hold the same numbers: read or refused, never misread.
  npy_case("big-endian float64", NpyBytes("{'descr': '>f8', 'fortran_order': False, 'shape': (3, 17), }", data), Expect::kEither);
  // Values: NaN and Inf in every column of one row, then the geometric checks.
  for (int column = 0; column < 17; ++column) {
    NpyArray a = good;
    a.data[17 + column] = column % 2 ? std::numeric_limits<double>::infinity() : std::nan("");
    npy_case("non-finite column " + std::to_string(column), NpyBytes(dict, DoublesBytes(a.data)), Expect::kRefused);
  }
  auto edited = [&](const std::string& what, const std::function<void(std::vector<double>&)>& edit) {
    NpyArray a = good;
    edit(a.data);
    npy_case(what, NpyBytes(dict, DoublesBytes(a.data)), Expect::kRefused);
  };
  edited("near 0", [](std::vector<double>& d) { d[15] = 0; });
  edited("negative near", [](std::vector<double>& d) { d[15] = -1; });
  edited("near beyond far", [](std::vector<double>& d) { d[15] = 50; });
  edited("zero focal", [](std::vector<double>& d) { d[14] = 0; });
  edited("negative height", [](std::vector<double>& d) { d[4] = -48; });
  edited("rotation scaled by 2", [](std::vector<double>& d) {
    for (int r = 0; r < 3; ++r) d[r * 5] *= 2;
  });
  edited("mirrored rotation", [](std::vector<double>& d) {
    for (int r = 0; r < 3; ++r) d[r * 5] = -d[r * 5];
  });
  edited("rotation all zero", [](std::vector<double>& d) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) d[r * 5 + c] = 0;
  });
  // Two photos from one spot is odd but possible: read or refused.
  {
    NpyArray a = good;
    std::copy(a.data.begin(), a.data.begin() + 17, a.data.begin() + 17);
    npy_case("two cameras at one pose (duplicate rows)", NpyBytes(dict, DoublesBytes(a.data)), Expect::kEither);
  }
}

// ---- COLMAP models, through normalize on a workspace whose sfm stage is recorded as done

ColmapModel SmallModel() {
  ColmapModel model;
  ColmapCamera camera;
  camera.camera_id = 1, camera.model_id = 2, camera.width = 64, camera.height = 48, camera.params = {60, 32, 24, 0.01};
  model.cameras[1] = camera;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i < 30; ++i) points.emplace_back(u(rng), u(rng), 5 + u(rng));
  for (uint32_t id = 1; id <= 3; ++id) {
    ColmapImage image;
    image.image_id = id, image.camera_id = 1, image.name = "img_00" + std::to_string(id - 1) + ".png";
    image.tvec = Eigen::Vector3d(-0.2 * id, 0.05 * id, 0);
    for (size_t p = 0; p < points.size(); ++p) {
      const Eigen::Vector3d x = points[p] + image.tvec;
      image.points2d.emplace_back(60 * x.x() / x.z() + 32, 60 * x.y() / x.z() + 24);
      image.point3d_ids.push_back(p + 1);
    }
    model.images[id] = image;
  }
  for (size_t p = 0; p < points.size(); ++p) {
    ColmapPoint3D point;
    point.point3d_id = p + 1, point.xyz = points[p], point.rgb = {10, 20, 30}, point.error = 0.5;
    for (uint32_t id = 1; id <= 3; ++id) point.track.push_back({id, static_cast<uint32_t>(p)});
    model.points3d[p + 1] = point;
  }
  return model;
}

TEST(BadInputCorpusTest, ColmapModels) {
  testing::TempDir dir;
  const fs::path base = dir / "base";
  {
    const Workspace ws(base);
    fs::create_directories(ws.SparseDir());
    WriteColmapModelBinary(SmallModel(), ws.SparseDir());
    StageRecord record;
    record.status = "done";
    ws.WriteStage("sfm", record);
  }
  const fs::path text = dir / "text";
  fs::create_directories(text);
  WriteColmapModelText(SmallModel(), text);
  int n = 0;
  // Each case: a copy of the base workspace with its model files replaced.
  auto model_case = [&](const std::string& what, const std::map<std::string, std::string>& files, const std::string& culprit, Expect expect) {
    const fs::path ws = dir / ("ws" + std::to_string(n));
    fs::copy(base, ws, fs::copy_options::recursive);
    const fs::path sparse = ws / "colmap/sparse/0";
    for (const auto& [name, bytes] : files) {
      if (name.find(".txt") != std::string::npos) fs::remove(sparse / (name.substr(0, name.size() - 4) + ".bin"));
      if (bytes == "<remove>") fs::remove(sparse / name);
      else testing::WriteBytes(sparse / name, bytes);
    }
    RunCase("colmap " + std::to_string(n++) + " (" + what + ")", {"normalize", "--workspace", ws.string()}, ws, culprit, expect);
  };
  model_case("the good model", {}, "", Expect::kAccepted);
  for (const char* file : {"cameras.bin", "images.bin", "points3D.bin"}) {
    const std::string bytes = ReadFile(base / "colmap/sparse/0" / file);
    for (int k = 0; k < 8; ++k)
      model_case(std::string("truncated ") + file, {{file, bytes.substr(0, bytes.size() * k / 8)}}, file, Expect::kRefused);
    model_case(std::string("trailing byte in ") + file, {{file, bytes + "x"}}, file, Expect::kRefused);
    for (int k = 0; k < 8; ++k) model_case(std::string("bit flip in ") + file, {{file, FlipBit(bytes, 523u * k + 5)}}, "sparse", Expect::kEither);
  }
  model_case("no images.bin", {{"images.bin", "<remove>"}}, "images", Expect::kRefused);
  model_case("no points3D.bin", {{"points3D.bin", "<remove>"}}, "points3D", Expect::kRefused);
  // Text models: the good one, then broken lines.
  const std::string cameras = ReadFile(text / "cameras.txt"), images = ReadFile(text / "images.txt"), points = ReadFile(text / "points3D.txt");
  auto as_text = [&](const std::string& c, const std::string& i, const std::string& p) {
    return std::map<std::string, std::string>{{"cameras.txt", c}, {"images.txt", i}, {"points3D.txt", p}};
  };
  model_case("the good model as text", as_text(cameras, images, points), "", Expect::kAccepted);
  auto replace = replace_first;
  model_case("unknown camera model", as_text(replace(cameras, "SIMPLE_RADIAL", "FISHEYE_DELUXE"), images, points), "cameras.txt", Expect::kRefused);
  model_case("missing camera parameter", as_text(replace(cameras, " 0.01", ""), images, points), "cameras.txt", Expect::kRefused);
  model_case("camera parameter not a number", as_text(replace(cameras, " 0.01", " zero"), images, points), "cameras.txt", Expect::kRefused);
  model_case("NaN focal", as_text(replace(cameras, " 60 ", " nan "), images, points), "cameras.txt", Expect::kRefused);
  model_case("image of a camera that does not exist", as_text(cameras, replace(images, " 1 img_000.png", " 7 img_000.png"), points), "sparse/0",
             Expect::kRefused);
  model_case("image line cut short", as_text(cameras, replace(images, " 1 img_001.png", ""), points), "images.txt", Expect::kRefused);
  {
    ColmapModel infinite = SmallModel();
    infinite.images[3].tvec.x() = std::numeric_limits<double>::infinity();
    const fs::path inf_dir = dir / "infinite";
    fs::create_directories(inf_dir);
    WriteColmapModelText(infinite, inf_dir);
    model_case("infinite translation", as_text(cameras, ReadFile(inf_dir / "images.txt"), points), "images.txt", Expect::kRefused);
  }
  model_case("point of an image that does not exist", as_text(cameras, images, replace(points, " 3 29", " 9 29")), "sparse/0", Expect::kRefused);
  model_case("point xyz not numbers", as_text(cameras, images, replace(points, "\n1 ", "\n1 x y z ")), "points3D.txt", Expect::kRefused);
  model_case("garbage line", as_text(cameras + "what is this\n", images, points), "cameras.txt", Expect::kRefused);
  model_case("empty cameras.txt", as_text("", images, points), "sparse/0", Expect::kRefused);
  model_case("empty images.txt", as_text(cameras, "", points), "sparse/0", Expect::kRefused);
}

// ---- JSON: instant-ngp transforms.json, Blender transforms_*.json, the workspace's own files

TEST(BadInputCorpusTest, JsonFiles) {
  LlffFixture f;
  const fs::path ngp = f.dir / "ngp";
  fs::create_directories(ngp / "images");
  json frames = json::array();
  for (int i = 0; i < 3; ++i) {
    const std::string name = "img_00" + std::to_string(i) + ".png";
    fs::copy_file(f.good / "images" / name, ngp / "images" / name);
    frames.push_back({{"file_path", "images/" + name},
                      {"transform_matrix", {{1, 0, 0, 0.1 * i}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}}}});
  }
  const json good = {{"fl_x", 50}, {"fl_y", 50}, {"cx", 32}, {"cy", 24}, {"w", 64}, {"h", 48}, {"frames", frames}};
  int n = 0;
  auto ngp_case = [&](const std::string& what, const std::string& text, const std::string& culprit, Expect expect) {
    const fs::path file = ngp / ("transforms_" + std::to_string(n) + ".json");
    testing::WriteBytes(file, text);
    RunCase("transforms " + std::to_string(n++) + " (" + what + ")", {"import-transforms", "--file", file.string(), "--workspace", f.ws.string()}, f.ws,
            culprit.empty() ? file.filename().string() : culprit, expect);
  };
  const std::string good_text = good.dump(1);
  // The good file, checked once in a workspace of its own (it would replace the fixture's scene).
  testing::WriteBytes(ngp / "good.json", good_text);
  RunCase("transforms good", {"import-transforms", "--file", (ngp / "good.json").string(), "--workspace", (f.dir / "ngp_ws").string()},
          f.dir / "unused", "", Expect::kAccepted);
  for (int k = 0; k < 10; ++k) ngp_case("truncated", good_text.substr(0, good_text.size() * k / 10), "", Expect::kRefused);
  for (const char* text : {"[]", "\"frames\"", "42", "null", "{}", "{\"frames\": {}}", "{\"frames\": []}", "{\"frames\": [1, 2]}", "\xff\xfe{}"})
    ngp_case(std::string("not a scene: ") + text, text, "", Expect::kRefused);
  auto edited = [&](const std::string& what, const std::function<void(json&)>& edit, Expect expect = Expect::kRefused) {
    json j = good;
    edit(j);
    ngp_case(what, j.dump(), "", expect);
  };
  edited("no focal", [](json& j) { j.erase("fl_x"), j.erase("fl_y"); });
  edited("negative focal", [](json& j) { j["fl_x"] = -50; });
  edited("focal a string", [](json& j) { j["fl_x"] = "fifty"; });
  edited("focal null", [](json& j) { j["fl_x"] = nullptr; });
  edited("focal 1e308", [](json& j) { j["fl_x"] = 1e308, j["fl_y"] = 1e308; }, Expect::kEither);
  edited("width 0", [](json& j) { j["w"] = 0; });
  edited("no w and h (taken from the images)", [](json& j) { j.erase("w"), j.erase("h"); }, Expect::kAccepted);
  edited("frame without file_path", [](json& j) { j["frames"][1].erase("file_path"); });
  edited("file_path a number", [](json& j) { j["frames"][1]["file_path"] = 7; });
  // instant-ngp trains on the frames whose images it finds: a missing one is skipped with a notice.
  edited("file_path to a missing image (skipped)", [](json& j) { j["frames"][1]["file_path"] = "images/nope.png"; }, Expect::kAccepted);
  edited("every file_path missing", [](json& j) {
    for (json& frame : j["frames"]) frame["file_path"] = "images/nope.png";
  });
  edited("a fisheye camera_model (undistorted on import)", [](json& j) { j["camera_model"] = "OPENCV_FISHEYE", j["k1"] = 0.05; }, Expect::kAccepted);
  edited("a fisheye with a tangential term", [](json& j) { j["camera_model"] = "OPENCV_FISHEYE", j["p1"] = 0.001; });
  edited("is_fisheye not a boolean", [](json& j) { j["is_fisheye"] = "yes"; });
  edited("a panorama camera_model", [](json& j) { j["camera_model"] = "EQUIRECTANGULAR"; });
  edited("k3 not zero", [](json& j) { j["k3"] = 0.05; });
  edited("file_path to a folder", [](json& j) { j["frames"][1]["file_path"] = "images"; });
  edited("two frames of one image", [](json& j) { j["frames"][1]["file_path"] = j["frames"][0]["file_path"]; });
  edited("no transform_matrix", [](json& j) { j["frames"][2].erase("transform_matrix"); });
  edited("3x4 transform_matrix (the last row implied)", [](json& j) { j["frames"][2]["transform_matrix"].erase(3); }, Expect::kEither);
  edited("4x3 transform_matrix", [](json& j) {
    for (auto& row : j["frames"][2]["transform_matrix"]) row.erase(3);
  });
  edited("transform_matrix of strings", [](json& j) { j["frames"][2]["transform_matrix"][0][0] = "1"; });
  edited("transform_matrix with null", [](json& j) { j["frames"][2]["transform_matrix"][1][3] = nullptr; });
  edited("transform_matrix scaled rotation", [](json& j) { j["frames"][2]["transform_matrix"][0][0] = 3; });
  edited("transform_matrix all zero", [](json& j) {
    for (auto& row : j["frames"][2]["transform_matrix"])
      for (auto& v : row) v = 0;
  });
  ngp_case("number too large for a double", replace_first(good_text, "50", "1e999"), "", Expect::kRefused);

  // Blender: transforms_train.json beside train/ images.
  const fs::path blender_good = f.dir / "blender";
  fs::create_directories(blender_good / "train");
  json bframes = json::array();
  for (int i = 0; i < 3; ++i) {
    fs::copy_file(f.good / ("images/img_00" + std::to_string(i) + ".png"), blender_good / "train" / ("r_" + std::to_string(i) + ".png"));
    bframes.push_back({{"file_path", "./train/r_" + std::to_string(i)},
                       {"transform_matrix", {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 4.0 + i}, {0, 0, 0, 1}}}});
  }
  const json bgood = {{"camera_angle_x", 0.69}, {"frames", bframes}};
  auto blender_case = [&](const std::string& what, const std::string& text, Expect expect) {
    const fs::path scene = f.dir / ("blender_" + std::to_string(n));
    fs::copy(blender_good, scene, fs::copy_options::recursive);
    testing::WriteBytes(scene / "transforms_train.json", text);
    RunCase("blender " + std::to_string(n++) + " (" + what + ")", {"import-blender", "--scene", scene.string(), "--workspace", f.ws.string(), "--resolution", "32"},
            f.ws, "transforms_train.json", expect);
  };
  const std::string btext = bgood.dump(1);
  for (int k = 0; k < 8; ++k) blender_case("truncated", btext.substr(0, btext.size() * k / 8), Expect::kRefused);
  for (const auto& [what, edit] : std::vector<std::pair<std::string, std::function<void(json&)>>>{
           {"no camera_angle_x", [](json& j) { j.erase("camera_angle_x"); }},
           {"camera_angle_x 0", [](json& j) { j["camera_angle_x"] = 0; }},
           {"camera_angle_x 4", [](json& j) { j["camera_angle_x"] = 4; }},
           {"camera_angle_x a string", [](json& j) { j["camera_angle_x"] = "wide"; }},
           {"no frames", [](json& j) { j.erase("frames"); }},
           {"missing image", [](json& j) { j["frames"][0]["file_path"] = "./train/r_9"; }},
           {"matrix of 3 rows", [](json& j) { j["frames"][0]["transform_matrix"].erase(0); }},
           {"NaN in a matrix (as a string)", [](json& j) { j["frames"][0]["transform_matrix"][0][0] = "NaN"; }}}) {
    json j = bgood;
    edit(j);
    blender_case(what, j.dump(), Expect::kRefused);
  }

  // The workspace's own files: a damaged manifest.json or cameras.json is named, not overwritten.
  const std::string manifest = ReadFile(f.ws / "manifest.json"), cameras = ReadFile(f.ws / "scene/cameras.json");
  auto workspace_case = [&](const std::string& what, const fs::path& file, const std::string& text, const std::vector<std::string>& args) {
    testing::WriteBytes(file, text);
    RunCase("workspace " + std::to_string(n++) + " (" + what + ")", args, f.ws, file.filename().string(), Expect::kRefused);
  };
  const std::vector<std::string> export_llff = {"export", "--workspace", f.ws.string(), "--format", "llff"};
  for (int k = 0; k < 6; ++k) workspace_case("truncated manifest", f.ws / "manifest.json", manifest.substr(0, manifest.size() * k / 6), export_llff);
  workspace_case("manifest of another tool", f.ws / "manifest.json", "{\"format\": \"something-else\", \"version\": 1}", export_llff);
  workspace_case("manifest of a future version", f.ws / "manifest.json", replace_first(manifest, "\"version\": 1", "\"version\": 99"), export_llff);
  workspace_case("manifest stages a list", f.ws / "manifest.json", "{\"format\": \"sparsenvs-workspace\", \"version\": 1, \"stages\": []}", export_llff);
  testing::WriteBytes(f.ws / "manifest.json", manifest);
  for (int k = 1; k < 6; ++k) workspace_case("truncated cameras.json", f.ws / "scene/cameras.json", cameras.substr(0, cameras.size() * k / 6), export_llff);
  json c = json::parse(cameras);
  c["views"][0]["cam_from_world"]["centre"][0] = nullptr;
  workspace_case("cameras.json centre null", f.ws / "scene/cameras.json", c.dump(), export_llff);
  c = json::parse(cameras);
  c["views"][0]["near"] = 30;
  workspace_case("cameras.json near beyond far", f.ws / "scene/cameras.json", c.dump(), export_llff);
  c = json::parse(cameras);
  c["views"][1]["cam_from_world"]["rotation"][0][0] = 2;
  workspace_case("cameras.json rotation not orthonormal", f.ws / "scene/cameras.json", c.dump(), export_llff);
  c = json::parse(cameras);
  c["views"] = json::array();
  workspace_case("cameras.json without views", f.ws / "scene/cameras.json", c.dump(), export_llff);
  testing::WriteBytes(f.ws / "scene/cameras.json", cameras);

  // Splats that are not there, or not splats (a --method that is not one is a usage error, exit 2:
  // splat_finetune_test).
  const std::string ws = f.ws.string();
  RunCase("splats export without splats", {"export", "--workspace", ws, "--format", "3dgs-ply"}, f.ws, "latest.ckpt", Expect::kRefused);
  RunCase("splats bench without splats", {"bench-splats", "--workspace", ws}, f.ws, "latest.ckpt", Expect::kRefused);
  RunCase("splats before infer", {"finetune", "--workspace", ws, "--method", "splats", "--steps", "10"}, f.ws, "infer", Expect::kRefused);
  fs::create_directories(f.ws / "model/splats");
  for (const auto& [what, bytes] : std::vector<std::pair<std::string, std::string>>{
           {"junk", "not a checkpoint"}, {"empty", ""}, {"truncated magic", "SNVCKPT"}}) {
    workspace_case("splats checkpoint " + what, f.ws / "model/splats/latest.ckpt", bytes, {"export", "--workspace", ws, "--format", "3dgs-ply"});
  }
  fs::remove_all(f.ws / "model/splats");
}

// ---- photo folders given to sfm (refused before COLMAP runs)

TEST(BadInputCorpusTest, PhotoFolders) {
  testing::TempDir dir;
  const fs::path ws = dir / "ws";
  const std::string photo = Encode(SmoothImage(64, 48, CV_8UC3, 1), ".png"), other = Encode(SmoothImage(64, 48, CV_8UC3, 2), ".png");
  int n = 0;
  auto folder_case = [&](const std::string& what, const std::map<std::string, std::string>& files, const std::string& culprit) {
    const fs::path images = dir / ("photos_" + std::to_string(n));
    fs::create_directories(images);
    for (const auto& [name, bytes] : files) testing::WriteBytes(images / name, bytes);
    RunCase("photos " + std::to_string(n++) + " (" + what + ")", {"sfm", "--images", images.string(), "--workspace", ws.string()}, dir / "ws",
            culprit, Expect::kRefused);
    EXPECT_FALSE(fs::exists(ws)) << what << ": nothing may be written";
  };
  folder_case("empty folder", {}, "holds no images");
  folder_case("only text files", {{"notes.txt", "hello"}, {"list.csv", "a,b"}}, "holds no images");
  folder_case("one photo", {{"a.png", photo}}, "at least 2");
  folder_case("two identical photos", {{"a.png", photo}, {"b b.png", photo}}, "identical");
  folder_case("three photos, two identical", {{"a.png", photo}, {"b.png", other}, {"c.png", photo}}, "identical");
  folder_case("mixed sizes", {{"a.png", photo}, {"b.png", Encode(SmoothImage(60, 48, CV_8UC3, 3), ".png")}}, "one camera");
  folder_case("a truncated photo", {{"a.png", photo}, {"b.png", other.substr(0, other.size() / 2)}}, "b.png");
  folder_case("a zero-byte photo", {{"a.png", photo}, {"ü.jpg", ""}}, "ü.jpg");
  folder_case("a photo claiming 100000 x 100000", {{"a.png", photo}, {"big.png", PngClaiming(100000, 100000)}}, "big.png");
  RunCase("missing folder", {"sfm", "--images", (dir / "nope").string(), "--workspace", ws.string()}, dir / "ws", "nope", Expect::kRefused);
  testing::WriteBytes(dir / "file.png", photo);
  RunCase("a file, not a folder", {"sfm", "--images", (dir / "file.png").string(), "--workspace", ws.string()}, dir / "ws", "file.png", Expect::kRefused);
}

}  // namespace
}  // namespace sparsenvs
