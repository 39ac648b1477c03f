#include "io/colmap_model.h"

#include <gtest/gtest.h>

#include <cstring>

#include "io/atomic_file.h"
#include "io/check.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

ColmapModel SampleModel() {
  ColmapModel m;
  m.cameras[1] = {1, 1, 640, 480, {500.125, 501.5, 320.25, 239.75}};                          // PINHOLE
  m.cameras[7] = {7, 4, 1008, 756, {800, 801, 504, 378, 0.01, -0.002, 1e-4, -3e-5}};          // OPENCV
  ColmapImage a;
  a.image_id = 3, a.qvec = {0.9, 0.1, -0.3, 0.2}, a.tvec = {0.1, -2.5, 1e-17}, a.camera_id = 1, a.name = "IMG 0001.jpg";
  a.points2d = {{10.5, 20.25}, {30.125, 40.0}, {1.0 / 3.0, 2.0 / 3.0}};
  a.point3d_ids = {5, kInvalidPoint3DId, 9};
  ColmapImage b;
  b.image_id = 4, b.qvec = {1, 0, 0, 0}, b.tvec = {1, 2, 3}, b.camera_id = 7, b.name = "b.png";
  b.points2d = {{11, 12}};
  b.point3d_ids = {5};
  ColmapImage c;  // an image with no keypoints: an empty second line in images.txt
  c.image_id = 8, c.camera_id = 1, c.name = "c.png";
  a.qvec.normalize();
  m.images = {{3, a}, {4, b}, {8, c}};
  m.points3d[5] = {5, {0.5, -1.25, 3.0}, {255, 0, 17}, 0.75, {{3, 0}, {4, 0}}};
  m.points3d[9] = {9, {1e-9, 1e9, -7.0 / 3.0}, {1, 2, 3}, 1.5, {{3, 2}}};
  return m;
}

void ExpectSameModel(const ColmapModel& x, const ColmapModel& y) {
  ASSERT_EQ(x.cameras.size(), y.cameras.size());
  for (const auto& [id, c] : x.cameras) {
    const auto& d = y.cameras.at(id);
    EXPECT_EQ(c.model_id, d.model_id);
    EXPECT_EQ(c.width, d.width);
    EXPECT_EQ(c.height, d.height);
    EXPECT_EQ(c.params, d.params);
  }
  ASSERT_EQ(x.images.size(), y.images.size());
  for (const auto& [id, i] : x.images) {
    const auto& j = y.images.at(id);
    EXPECT_EQ(i.qvec, j.qvec);
    EXPECT_EQ(i.tvec, j.tvec);
    EXPECT_EQ(i.camera_id, j.camera_id);
    EXPECT_EQ(i.name, j.name);
    EXPECT_EQ(i.points2d, j.points2d);
    EXPECT_EQ(i.point3d_ids, j.point3d_ids);
  }
  ASSERT_EQ(x.points3d.size(), y.points3d.size());
  for (const auto& [id, p] : x.points3d) {
    const auto& q = y.points3d.at(id);
    EXPECT_EQ(p.xyz, q.xyz);
    EXPECT_EQ(p.rgb, q.rgb);
    EXPECT_EQ(p.error, q.error);
    ASSERT_EQ(p.track.size(), q.track.size());
    for (size_t k = 0; k < p.track.size(); ++k) {
      EXPECT_EQ(p.track[k].image_id, q.track[k].image_id);
      EXPECT_EQ(p.track[k].point2d_idx, q.track[k].point2d_idx);
    }
  }
}

TEST(ColmapModelTest, BinaryAndTextRoundTripExactly) {
  testing::TempDir dir;
  const ColmapModel model = SampleModel();
  WriteColmapModelBinary(model, dir.path() / "bin");
  WriteColmapModelText(model, dir.path() / "txt");
  ExpectSameModel(model, ReadColmapModel(dir.path() / "bin"));
  ExpectSameModel(model, ReadColmapModel(dir.path() / "txt"));
  // bin -> txt -> bin reproduces the bytes.
  WriteColmapModelBinary(ReadColmapModelText(dir.path() / "txt"), dir.path() / "bin2");
  for (const char* f : {"cameras.bin", "images.bin", "points3D.bin"})
    EXPECT_EQ(ReadFile(dir.path() / "bin" / f), ReadFile(dir.path() / "bin2" / f)) << f;
}

template <typename T>
void Append(std::string* s, T v) {
  s->append(reinterpret_cast<const char*>(&v), sizeof(T));
}

TEST(ColmapModelTest, ReadsBytesLaidOutPerTheColmapSpec) {
  // cameras.bin written by hand: uint64 count; uint32 id, int32 model, uint64 w, uint64 h, doubles.
  std::string cameras, images, points;
  Append<uint64_t>(&cameras, 1);
  Append<uint32_t>(&cameras, 2);
  Append<int32_t>(&cameras, 2);  // SIMPLE_RADIAL: f, cx, cy, k
  Append<uint64_t>(&cameras, 100);
  Append<uint64_t>(&cameras, 50);
  for (double p : {90.0, 50.0, 25.0, -0.05}) Append<double>(&cameras, p);
  Append<uint64_t>(&images, 1);
  Append<uint32_t>(&images, 11);
  for (double q : {1.0, 0.0, 0.0, 0.0, 4.0, 5.0, 6.0}) Append<double>(&images, q);
  Append<uint32_t>(&images, 2);
  images += std::string("x.jpg") + '\0';
  Append<uint64_t>(&images, 0);
  Append<uint64_t>(&points, 0);
  testing::TempDir dir;
  testing::WriteBytes(dir / "cameras.bin", cameras);
  testing::WriteBytes(dir / "images.bin", images);
  testing::WriteBytes(dir / "points3D.bin", points);
  const ColmapModel m = ReadColmapModel(dir.path());
  const Camera camera = CameraFromColmap(m.cameras.at(2));
  EXPECT_EQ(camera.width, 100);
  EXPECT_EQ(camera.fx, 90);
  EXPECT_EQ(camera.fy, 90);
  EXPECT_EQ(camera.cy, 25);
  EXPECT_EQ(camera.distortion[0], -0.05);
  EXPECT_EQ(m.images.at(11).name, "x.jpg");
  EXPECT_EQ(m.images.at(11).tvec, Eigen::Vector3d(4, 5, 6));
}

void ExpectReadFails(const fs::path& dir, const std::string& file_in_message) {
  testing::ExpectError([&] { ReadColmapModel(dir); }, file_in_message);
}

TEST(ColmapModelTest, EveryTruncationOfEveryBinaryFileIsRejected) {
  testing::TempDir dir;
  WriteColmapModelBinary(SampleModel(), dir.path());
  for (const char* f : {"cameras.bin", "images.bin", "points3D.bin"}) {
    const std::string good = ReadFile(dir / f);
    for (size_t n = 0; n < good.size(); ++n) {
      testing::WriteBytes(dir / f, good.substr(0, n));
      ExpectReadFails(dir.path(), f);
    }
    testing::WriteBytes(dir / f, good + "x");  // trailing garbage
    ExpectReadFails(dir.path(), f);
    testing::WriteBytes(dir / f, good);
  }
  ReadColmapModel(dir.path());  // and the intact files still read
}

TEST(ColmapModelTest, BitFlipsAreRejectedOrReadAsValidModels) {
  // A flipped bit may still give a well-formed model (a changed coordinate); it must never crash
  // or read out of bounds, and whatever is accepted must satisfy the reader's own checks.
  testing::TempDir dir;
  WriteColmapModelBinary(SampleModel(), dir.path());
  const std::string good = ReadFile(dir / "images.bin");
  int rejected = 0;
  for (size_t byte = 0; byte < good.size(); byte += 3) {
    std::string bad = good;
    bad[byte] ^= 0x40;
    testing::WriteBytes(dir / "images.bin", bad);
    try {
      const ColmapModel m = ReadColmapModel(dir.path());
      for (const auto& [id, image] : m.images) EXPECT_TRUE(m.cameras.count(image.camera_id));
    } catch (const Error&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 0);
}

TEST(ColmapModelTest, TextErrorsNameFileAndLine) {
  testing::TempDir dir;
  WriteColmapModelText(SampleModel(), dir.path());
  const std::string cameras = ReadFile(dir / "cameras.txt");
  auto with_cameras = [&](const std::string& text, const std::string& expect) {
    testing::WriteBytes(dir / "cameras.txt", text);
    ExpectReadFails(dir.path(), expect);
  };
  with_cameras("1 PINHOLE 640 480 500 500 320\n", "cameras.txt:1");            // too few params
  with_cameras("1 FISHY 640 480 500 500 320 240\n", "cameras.txt:1");          // unknown model
  with_cameras("# c\n1 PINHOLE 640 480 nan 500 320 240\n", "cameras.txt:2");   // NaN
  with_cameras("1 PINHOLE 640 480 inf 500 320 240\n", "cameras.txt:1");        // Inf
  with_cameras("1 PINHOLE 640 480 5x0 500 320 240\n", "cameras.txt:1");        // garbage number
  with_cameras("7 OPENCV 1008 756 800 801 504 378 0 0 0 0\n", "camera 1");     // image refers to a missing camera
  testing::WriteBytes(dir / "cameras.txt", cameras);
  ReadColmapModel(dir.path());
  fs::remove(dir / "points3D.txt");
  ExpectReadFails(dir.path(), "points3D.txt");
}

TEST(ColmapModelTest, CameraConversionsPickTheSimplestExactModel) {
  Camera c;
  c.width = 100, c.height = 80, c.fx = c.fy = 90, c.cx = 50, c.cy = 40;
  EXPECT_EQ(ColmapFromCamera(c, 1).model_id, 0);  // SIMPLE_PINHOLE
  c.distortion[0] = 0.1;
  EXPECT_EQ(ColmapFromCamera(c, 1).model_id, 2);  // SIMPLE_RADIAL
  c.distortion[1] = 0.01;
  EXPECT_EQ(ColmapFromCamera(c, 1).model_id, 3);  // RADIAL
  c.fy = 91;
  EXPECT_EQ(ColmapFromCamera(c, 1).model_id, 4);  // OPENCV
  c.distortion = {0, 0, 0, 0};
  EXPECT_EQ(ColmapFromCamera(c, 1).model_id, 1);  // PINHOLE
  for (auto d : std::vector<std::array<double, 4>>{{0, 0, 0, 0}, {0.1, 0, 0, 0}, {0.1, 0.2, 0, 0}, {0.1, 0.2, 0.3, 0.4}}) {
    Camera x = c;
    x.fy = x.fx;
    x.distortion = d;
    const Camera y = CameraFromColmap(ColmapFromCamera(x, 3));
    EXPECT_EQ(y.fx, x.fx);
    EXPECT_EQ(y.fy, x.fy);
    EXPECT_EQ(y.distortion, x.distortion);
  }
  EXPECT_THROW(CameraFromColmap({1, 5, 10, 10, std::vector<double>(8, 1.0)}), Error);  // OPENCV_FISHEYE
}

}  // namespace
}  // namespace sparsenvs
