// The few-view solver on matches made from a known geometry (no COLMAP): three cameras around a
// cloud of points, keypoints projected through the camera model written out here, and a fourth
// photo with too few matches to be placed.
#include "pipeline/sfm/few_view_sfm.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstring>
#include <random>
#include <tuple>

#include "io/atomic_file.h"
#include "io/check.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

constexpr double kF = 300, kCx = 160, kCy = 120, kK1 = 0.02;  // SIMPLE_RADIAL, 320 x 240

struct TrueCamera {
  Eigen::Matrix3d rotation;  // cam_from_world
  Eigen::Vector3d centre;
};

// A camera at `centre` looking at `target` (y down, z forward, as COLMAP).
TrueCamera LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - centre).normalized();
  const Eigen::Vector3d x = Eigen::Vector3d::UnitY().cross(z).normalized() * -1;
  const Eigen::Vector3d y = z.cross(x);
  TrueCamera c;
  c.rotation.row(0) = x.transpose(), c.rotation.row(1) = y.transpose(), c.rotation.row(2) = z.transpose();
  c.centre = centre;
  return c;
}

// COLMAP's SIMPLE_RADIAL projection: u = f x (1 + k r^2) + cx.
Eigen::Vector2d Project(const TrueCamera& c, const Eigen::Vector3d& point) {
  const Eigen::Vector3d p = c.rotation * (point - c.centre);
  const double x = p.x() / p.z(), y = p.y() / p.z(), radial = 1 + kK1 * (x * x + y * y);
  return {kF * x * radial + kCx, kF * y * radial + kCy};
}

Eigen::Matrix3d RotationOf(const ColmapImage& image) {
  return Eigen::Quaterniond(image.qvec[0], image.qvec[1], image.qvec[2], image.qvec[3]).toRotationMatrix();
}
Eigen::Vector3d CentreOf(const ColmapImage& image) { return -RotationOf(image).transpose() * image.tvec; }

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle() * 180 / M_PI;
}

const std::vector<TrueCamera>& Cameras() {
  static const std::vector<TrueCamera> cameras = {LookAt({0, 0, 0}, {0, 0, 5}), LookAt({0.6, 0.05, 0.1}, {0, 0, 5}),
                                                  LookAt({-0.5, -0.1, 0.2}, {0, 0, 5}), LookAt({0.2, 0.3, 0}, {0, 0, 5})};
  return cameras;
}

// 300 points 4-6 in front of the cameras, seen by all four, keypoints with `noise` px of Gaussian
// noise per axis. Keypoint k of every photo is point k; the fourth photo shares only 6 points.
MatchDatabase KnownScene(double noise_px) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> lateral(-1.5, 1.5), depth(4, 6);
  std::normal_distribution<double> noise(0, 1);
  std::vector<Eigen::Vector3d> points(300);
  for (auto& p : points) p = {lateral(rng), lateral(rng), depth(rng)};
  MatchDatabase db;
  ColmapCamera camera;
  camera.camera_id = 1, camera.model_id = 2, camera.width = 320, camera.height = 240;
  camera.params = {kF, kCx, kCy, kK1};
  db.cameras[1] = camera;
  for (uint32_t i = 0; i < Cameras().size(); ++i) {
    MatchDatabase::Image image;
    image.image_id = i + 1, image.camera_id = 1, image.name = "photo" + std::to_string(i) + ".jpg";
    for (const auto& p : points) image.keypoints.push_back(Project(Cameras()[i], p) + noise_px * Eigen::Vector2d(noise(rng), noise(rng)));
    db.images[i + 1] = image;
  }
  for (uint32_t a = 1; a <= 4; ++a)
    for (uint32_t b = a + 1; b <= 4; ++b)
      for (uint32_t k = 0; k < (b == 4 ? 6u : points.size()); ++k) db.matches[{a, b}].push_back({k, k});
  return db;
}

TEST(FewViewSfmTest, KnownCamerasAreRecoveredUpToScaleAndAPhotoWithFewMatchesIsLeftOut) {
  // Exact matches give the cameras exactly; 0.3 px of noise moves the relative rotations by up to
  // ~0.3 degrees here (a narrow cloud: the error grows linearly with the noise, measured 0.1 at 0.1 px).
  for (const auto& [noise, degrees, ratio_error] : {std::tuple{0.0, 1e-4, 1e-5}, std::tuple{0.3, 0.6, 0.03}}) {
    SCOPED_TRACE(noise);
    const FewViewSfmResult r = SolveFewViews(KnownScene(noise), FewViewSfmOptions{});
    ASSERT_EQ(r.model.images.size(), 3u);
    ASSERT_EQ(r.unregistered.size(), 1u);
    EXPECT_EQ(r.unregistered[0].rfind("photo3.jpg (", 0), 0u) << r.unregistered[0];
    EXPECT_LT(r.mean_reprojection_px, 1e-3 + 2 * noise);
    EXPECT_GT(r.model.points3d.size(), 250u);
    ASSERT_EQ(r.model.cameras.size(), 1u);
    EXPECT_DOUBLE_EQ(r.model.cameras.begin()->second.params[0], kF);  // the focal is held (refine_focal off)

    // Relative rotations, and the centres' triangle up to scale.
    std::vector<const ColmapImage*> solved(3);
    for (const auto& [id, image] : r.model.images) {
      ASSERT_GE(id, 1u);
      ASSERT_LE(id, 3u);
      solved[id - 1] = &image;
    }
    for (int a = 0; a < 3; ++a)
      for (int b = a + 1; b < 3; ++b) {
        const Eigen::Matrix3d truth = Cameras()[b].rotation * Cameras()[a].rotation.transpose();
        const Eigen::Matrix3d found = RotationOf(*solved[b]) * RotationOf(*solved[a]).transpose();
        EXPECT_LT(AngleDeg(truth, found), degrees) << a << " " << b;
      }
    auto side = [](const Eigen::Vector3d& a, const Eigen::Vector3d& b) { return (a - b).norm(); };
    const auto& c = Cameras();
    const double truth_ratio = side(c[0].centre, c[1].centre) / side(c[0].centre, c[2].centre);
    const double found_ratio = side(CentreOf(*solved[0]), CentreOf(*solved[1])) / side(CentreOf(*solved[0]), CentreOf(*solved[2]));
    EXPECT_NEAR(found_ratio / truth_ratio, 1, ratio_error);
    // Every 3-D point in front of the cameras that see it.
    for (const auto& [id, point] : r.model.points3d)
      for (const auto& t : point.track) {
        const ColmapImage& image = r.model.images.at(t.image_id);
        EXPECT_GT((RotationOf(image) * point.xyz + image.tvec).z(), 0);
      }
  }
}

TEST(FewViewSfmTest, TwoPhotosWithoutEnoughMatchesPlaceNothing) {
  MatchDatabase db;
  ColmapCamera camera;
  camera.camera_id = 1, camera.model_id = 0, camera.width = 320, camera.height = 240;
  camera.params = {kF, kCx, kCy};
  db.cameras[1] = camera;
  for (uint32_t i = 1; i <= 2; ++i) {
    MatchDatabase::Image image;
    image.image_id = i, image.camera_id = 1, image.name = "p" + std::to_string(i) + ".jpg";
    for (int k = 0; k < 10; ++k) image.keypoints.emplace_back(20.0 * k + i, 10.0 * k);
    db.images[i] = image;
  }
  for (uint32_t k = 0; k < 10; ++k) db.matches[{1, 2}].push_back({k, k});  // fewer than min_pair_inliers (15)
  const FewViewSfmResult r = SolveFewViews(db, FewViewSfmOptions{});
  EXPECT_TRUE(r.model.images.empty());
  ASSERT_EQ(r.unregistered.size(), 2u);
  EXPECT_NE(r.unregistered[0].find("no pair of photos has 15"), std::string::npos) << r.unregistered[0];
}

TEST(FewViewSfmTest, AMissingOrForeignDatabaseIsRefusedNamingIt) {
  testing::TempDir dir;
  testing::ExpectError([&] { ReadMatchDatabase(dir / "database.db"); }, "database.db: no COLMAP database here");
  WriteFileAtomic(dir / "text.db", "not an SQLite file, only text\n");
  testing::ExpectError([&] { ReadMatchDatabase(dir / "text.db"); }, "text.db: not a COLMAP database");
}

// The start focal sfm gives each mapper run: written into the cameras table (fx and fy where the
// model has both), the principal point and distortion kept, read back through SQLite itself.
TEST(FewViewSfmTest, TheStartFocalIsWrittenIntoTheCamerasTable) {
  testing::TempDir dir;
  const fs::path path = dir / "database.db";
  auto exec = [&](sqlite3* db, const std::string& sql) { ASSERT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, nullptr), SQLITE_OK) << sql; };
  auto write = [&](int64_t id, int model, const std::vector<double>& params) {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    exec(db, "CREATE TABLE IF NOT EXISTS cameras (camera_id INTEGER PRIMARY KEY, model INTEGER, width INTEGER, height INTEGER, params BLOB, "
             "prior_focal_length INTEGER)");
    sqlite3_stmt* s = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(db, "INSERT INTO cameras VALUES (?, ?, 640, 480, ?, 1)", -1, &s, nullptr), SQLITE_OK);
    sqlite3_bind_int64(s, 1, id), sqlite3_bind_int(s, 2, model);
    sqlite3_bind_blob(s, 3, params.data(), static_cast<int>(params.size() * sizeof(double)), SQLITE_TRANSIENT);
    EXPECT_EQ(sqlite3_step(s), SQLITE_DONE);
    sqlite3_finalize(s);
    sqlite3_close(db);
  };
  auto read = [&](int64_t id) {
    sqlite3* db = nullptr;
    EXPECT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    sqlite3_stmt* s = nullptr;
    EXPECT_EQ(sqlite3_prepare_v2(db, ("SELECT params FROM cameras WHERE camera_id = " + std::to_string(id)).c_str(), -1, &s, nullptr), SQLITE_OK);
    std::vector<double> params;
    if (sqlite3_step(s) == SQLITE_ROW) {
      params.resize(sqlite3_column_bytes(s, 0) / sizeof(double));
      std::memcpy(params.data(), sqlite3_column_blob(s, 0), params.size() * sizeof(double));
    }
    sqlite3_finalize(s);
    sqlite3_close(db);
    return params;
  };
  write(1, 2, {768, 320, 240, 0.03});            // SIMPLE_RADIAL: f cx cy k
  write(2, 4, {700, 710, 321, 239, 0.1, -0.2, 0.001, 0.002});  // OPENCV: fx fy cx cy k1 k2 p1 p2
  SetDatabaseFocal(path, 512.5);
  EXPECT_EQ(read(1), (std::vector<double>{512.5, 320, 240, 0.03}));
  EXPECT_EQ(read(2), (std::vector<double>{512.5, 512.5, 321, 239, 0.1, -0.2, 0.001, 0.002}));

  write(3, 5, {700, 700, 320, 240, 0, 0, 0, 0});  // OPENCV_FISHEYE: later stages do not read it
  testing::ExpectError([&] { SetDatabaseFocal(path, 400); }, "database.db: camera model 5 is not one sfm starts a focal for");
  EXPECT_EQ(read(1)[0], 512.5) << "nothing written when a camera is refused";
  testing::ExpectError([&] { SetDatabaseFocal(dir / "none.db", 400); }, "none.db: no COLMAP database here");
}

}  // namespace
}  // namespace sparsenvs
