// The splat fit (pipeline/stages/splat_fit.h) on a scene of known Gaussians: it recovers views it
// was not fitted to, a resumed fit is the unbroken one, a non-finite step is refused with the state
// kept; and the 3D Gaussian splatting PLY against that format's field list.
#include "pipeline/stages/splat_fit.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstring>
#include <fstream>
#include <random>

#include "io/atomic_file.h"
#include "io/check.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/stages/splat_ply.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

// A camera on a circle of radius 4 around the origin at angle `a` (radians), looking at it.
SplatCamera Orbit(double a, int w = 48, int h = 40) {
  SplatCamera c;
  c.width = w, c.height = h, c.fx = c.fy = 50, c.cx = w / 2.0, c.cy = h / 2.0;
  const Eigen::Vector3d centre(4 * std::sin(a), 0.3, -4 * std::cos(a));
  const Eigen::Vector3d forward = -centre.normalized(), right = Eigen::Vector3d::UnitY().cross(forward).normalized() * -1;
  const Eigen::Vector3d down = forward.cross(right);
  Eigen::Matrix3d R;
  R.row(0) = right, R.row(1) = down, R.row(2) = forward;
  for (int i = 0; i < 9; ++i) c.rotation[i] = R(i / 3, i % 3);
  for (int k = 0; k < 3; ++k) c.centre[k] = centre[k];
  return c;
}

Splats RandomSplats(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1, 1);
  Splats s;
  s.Resize(n);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) s.position[3 * i + k] = 0.8f * u(rng), s.log_scale[3 * i + k] = -2.2f + 0.4f * u(rng);
    s.rotation[4 * i] = 1.5f + u(rng);
    for (int k = 1; k < 4; ++k) s.rotation[4 * i + k] = u(rng);
    s.opacity[i] = 1 + u(rng);
    for (int k = 0; k < 12; ++k) s.sh[12 * i + k] = (k % 4 == 0 ? 1.5f : 0.2f) * u(rng);
  }
  return s;
}

FitView ViewOf(const Splats& truth, const SplatCamera& cam, const std::string& name) {
  FitView v;
  v.name = name, v.camera = cam;
  v.rgb = Rasterize(truth, cam, {0, 0, 0}).rgb;
  return v;
}

double Psnr(const std::vector<float>& a, const std::vector<float>& b) {
  double se = 0;
  for (size_t i = 0; i < a.size(); ++i) se += (a[i] - b[i]) * (a[i] - b[i]);
  return -10 * std::log10(se / a.size());
}

struct KnownScene {
  Splats truth = RandomSplats(60, 1);
  std::vector<FitView> views;
  SplatCamera unseen = Orbit(0.35);  // between the second and third fitted views
  KnownScene() {
    for (int k = 0; k < 6; ++k) views.push_back(ViewOf(truth, Orbit(-0.8 + 0.32 * k), "view" + std::to_string(k)));
  }
  // The truth moved: every centre by up to 0.25 (a few Gaussian widths), colours gone.
  SplatFitState Start() const {
    SplatFitState s;
    s.splats = truth;
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u(-0.25f, 0.25f);
    for (float& x : s.splats.position) x += u(rng);
    for (float& x : s.splats.sh) x = 0;
    s.extent = 1;
    return s;
  }
};

SplatFitOptions Options(int steps) {
  SplatFitOptions o;
  o.steps = steps;
  o.densify_every = 20, o.densify_from = 0.2, o.densify_until = 0.6;
  o.lr_position = 1e-3;
  return o;
}

TEST(SplatFitTest, RecoversAViewItWasNotFittedTo) {
  const KnownScene scene;
  SplatFitState state = scene.Start();
  const std::vector<float> truth = Rasterize(scene.truth, scene.unseen, {0, 0, 0}).rgb;
  const double before = Psnr(Rasterize(state.splats, scene.unseen, {0, 0, 0}).rgb, truth);
  int logged = 0;
  FitSplats(scene.views, Options(400), &state, [&](const SplatFitState&, const SplatFitLog& log) { logged = log.step; });
  const double after = Psnr(Rasterize(state.splats, scene.unseen, {0, 0, 0}).rgb, truth);
  EXPECT_EQ(logged, 400);
  EXPECT_EQ(state.step, 400);
  EXPECT_LT(before, 21);
  EXPECT_GT(after, before + 6) << "before " << before << " dB";
}

TEST(SplatFitTest, AResumedFitIsTheUnbrokenOne) {
  const KnownScene scene;
  SplatFitState straight = scene.Start();
  FitSplats(scene.views, Options(60), &straight);  // densifies at 20 and 40: splits and clones draw random numbers
  // The same fit killed after its checkpoint at step 30.
  testing::TempDir dir;
  SplatFitState first = scene.Start();
  struct Killed {};
  try {
    FitSplats(scene.views, Options(60), &first, [&](const SplatFitState& s, const SplatFitLog& log) {
      if (log.step < 30) return;
      Checkpoint c;
      PutSplatState(s, &c);
      SaveCheckpoint(c, dir / "latest.ckpt");
      throw Killed{};
    });
  } catch (const Killed&) {
  }
  SplatFitState resumed = GetSplatState(LoadCheckpoint(dir / "latest.ckpt"), "latest.ckpt");
  EXPECT_EQ(resumed.step, 30);
  FitSplats(scene.views, Options(60), &resumed);
  EXPECT_NE(straight.splats.size(), scene.truth.size()) << "the fit should have densified";
  EXPECT_EQ(resumed.splats.position, straight.splats.position);
  EXPECT_EQ(resumed.splats.sh, straight.splats.sh);
  EXPECT_EQ(resumed.adam_v.opacity, straight.adam_v.opacity);
}

TEST(SplatFitTest, ANonFiniteStepIsRefusedAndTheStateKept) {
  KnownScene scene;
  scene.views.resize(1);
  scene.views[0].rgb[10] = std::nanf("");
  SplatFitState state = scene.Start();
  FitSplats(scene.views, Options(0), &state);  // nothing to do
  const SplatFitState before = state;
  try {
    FitSplats(scene.views, Options(5), &state);
    FAIL() << "a NaN in the target should stop the fit";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("step 1 on view0"), std::string::npos) << e.what();
  }
  EXPECT_EQ(state.step, 0);
  EXPECT_EQ(state.splats.position, before.splats.position);
  EXPECT_EQ(state.adam_m.position, before.adam_m.position);
}

TEST(SplatPlyTest, WritesThe3dgsFieldsAndReadsThemBack) {
  // The reference implementation's field list for SH degree 1 (3 x 3 f_rest).
  std::vector<std::string> fields = {"x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"};
  for (int i = 0; i < 9; ++i) fields.push_back("f_rest_" + std::to_string(i));
  for (const char* f : {"opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"}) fields.push_back(f);
  EXPECT_EQ(SplatPlyProperties(), fields);
  const Splats s = RandomSplats(17, 3);
  testing::TempDir dir;
  WriteSplatPly(dir / "p.ply", s);
  const std::string bytes = ReadFile(dir / "p.ply");
  const size_t body = bytes.find("end_header\n") + 11;
  EXPECT_EQ(bytes.size() - body, 17u * fields.size() * 4);
  EXPECT_EQ(bytes.rfind("ply\nformat binary_little_endian 1.0\n", 0), 0u) << bytes.substr(0, body);
  EXPECT_NE(bytes.find("\nelement vertex 17\nproperty float x\n"), std::string::npos) << bytes.substr(0, body);
  // Gaussian 2's red f_rest_0..2 are its red coefficients 1..3, f_dc_1 its green constant.
  float row[26];
  std::memcpy(row, bytes.data() + body + 2 * sizeof row, sizeof row);
  EXPECT_EQ(row[0], s.position[6]);
  EXPECT_EQ(row[7], s.sh[24 + 4]);
  EXPECT_EQ(row[9], s.sh[24 + 1]);
  EXPECT_EQ(row[12], s.sh[24 + 4 + 1]);  // green's first
  EXPECT_EQ(row[18], s.opacity[2]);
  EXPECT_EQ(row[22], s.rotation[8]);
  const Splats back = ReadSplatPly(dir / "p.ply");
  EXPECT_EQ(back.position, s.position);
  EXPECT_EQ(back.sh, s.sh);
  EXPECT_EQ(back.opacity, s.opacity);
  EXPECT_EQ(back.log_scale, s.log_scale);
  EXPECT_EQ(back.rotation, s.rotation);
}

TEST(SplatPlyTest, ReadsDegreeThreeAndRefusesWhatIsNotOne) {
  testing::TempDir dir;
  // A degree-3 file (15 coefficients per channel) of one Gaussian: f_rest_k = k.
  std::string header = "ply\nformat binary_little_endian 1.0\nelement vertex 1\n";
  std::vector<float> row;
  for (const char* f : {"x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"}) header += std::string("property float ") + f + "\n", row.push_back(0.5f);
  for (int i = 0; i < 45; ++i) header += "property float f_rest_" + std::to_string(i) + "\n", row.push_back(static_cast<float>(i));
  for (const char* f : {"opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"}) header += std::string("property float ") + f + "\n", row.push_back(1);
  header += "end_header\n";
  testing::WriteBytes(dir / "d3.ply", header + std::string(reinterpret_cast<const char*>(row.data()), row.size() * 4));
  const Splats s = ReadSplatPly(dir / "d3.ply");
  ASSERT_EQ(s.size(), 1u);
  // Green's degree-1 coefficients are f_rest_15..17 in a degree-3 file.
  EXPECT_EQ(s.sh[4 + 1], 15);
  EXPECT_EQ(s.sh[8 + 3], 32);
  testing::WriteBytes(dir / "short.ply", header + "abc");
  testing::ExpectError([&] { ReadSplatPly(dir / "short.ply"); }, "bytes of vertices");
  testing::ExpectError([&] { ReadSplatPly(dir / "short.ply"); }, "short.ply");
  testing::WriteBytes(dir / "ascii.ply", "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nend_header\n");
  testing::ExpectError([&] { ReadSplatPly(dir / "ascii.ply"); }, "binary");
  testing::ExpectError([&] { ReadSplatPly(dir / "ascii.ply"); }, "ascii.ply");
  WriteSplatPly(dir / "ok.ply", RandomSplats(2, 1));
  std::string points = ReadFile(dir / "ok.ply");
  points.replace(points.find("property float opacity"), 22, "property float opacitx");
  testing::WriteBytes(dir / "nope.ply", points);
  testing::ExpectError([&] { ReadSplatPly(dir / "nope.ply"); }, "'opacity'");
  testing::ExpectError([&] { ReadSplatPly(dir / "nope.ply"); }, "nope.ply");
}

}  // namespace
}  // namespace sparsenvs
