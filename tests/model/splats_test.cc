// The splat rasteriser (model/splats.h) against independent references: a brute-force fp64
// evaluation of every Gaussian at every pixel (Eigen for the rotation and the covariance) for the
// forward pass, fp64 central differences of that reference for every gradient, and known
// geometries: one Gaussian's footprint in closed form, and a two-layer occlusion.
#include "model/splats.h"

#include <ATen/Parallel.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <vector>

namespace sparsenvs {
namespace {

// fp64 parameters, so that finite differences of the reference are clean.
struct Params {
  std::vector<double> position, log_scale, rotation, opacity, sh;
  size_t size() const { return opacity.size(); }
  std::vector<double>* Array(int a) { return a == 0 ? &position : a == 1 ? &log_scale : a == 2 ? &rotation : a == 3 ? &opacity : &sh; }
};
const char* kArrayNames[] = {"position", "log_scale", "rotation", "opacity", "sh"};

Splats ToSplats(const Params& p) {
  Splats s;
  auto f = [](const std::vector<double>& v) { return std::vector<float>(v.begin(), v.end()); };
  s.position = f(p.position), s.log_scale = f(p.log_scale), s.rotation = f(p.rotation), s.opacity = f(p.opacity), s.sh = f(p.sh);
  return s;
}
const std::vector<float>& Array(const Splats& s, int a) {
  return a == 0 ? s.position : a == 1 ? s.log_scale : a == 2 ? s.rotation : a == 3 ? s.opacity : s.sh;
}

struct Image {
  std::vector<double> rgb, depth, alpha;
  int stopped = 0;  // pixels that stopped before a Gaussian that reached them
};

// Every Gaussian at every pixel, written from the definitions in model/splats.h without the
// rasteriser's tiles, extents or vectors.
Image Reference(const Params& p, const SplatCamera& cam, const std::array<float, 3>& bg) {
  const int w = cam.width, h = cam.height, n = static_cast<int>(p.size());
  Eigen::Matrix3d W;
  for (int i = 0; i < 9; ++i) W(i / 3, i % 3) = cam.rotation[i];
  const Eigen::Vector3d centre(cam.centre[0], cam.centre[1], cam.centre[2]);
  struct G {
    double depth, u, v, opacity;
    Eigen::Matrix2d conic;
    Eigen::Vector3d colour;
  };
  std::vector<G> gs;
  std::vector<int> index;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d x(p.position[3 * i], p.position[3 * i + 1], p.position[3 * i + 2]);
    const Eigen::Vector3d t = W * (x - centre);
    if (t.z() < cam.near) continue;
    const Eigen::Quaterniond q(p.rotation[4 * i], p.rotation[4 * i + 1], p.rotation[4 * i + 2], p.rotation[4 * i + 3]);
    const Eigen::Matrix3d R = q.normalized().toRotationMatrix();
    const Eigen::Vector3d s(std::exp(p.log_scale[3 * i]), std::exp(p.log_scale[3 * i + 1]), std::exp(p.log_scale[3 * i + 2]));
    const Eigen::Matrix3d sigma = R * s.cwiseAbs2().asDiagonal() * R.transpose();
    const double lx = 1.3 * cam.cx / cam.fx, hx = 1.3 * (w - cam.cx) / cam.fx, ly = 1.3 * cam.cy / cam.fy, hy = 1.3 * (h - cam.cy) / cam.fy;
    const double jx = std::clamp(t.x() / t.z(), -lx, hx) * t.z(), jy = std::clamp(t.y() / t.z(), -ly, hy) * t.z();
    Eigen::Matrix<double, 2, 3> J;
    J << cam.fx / t.z(), 0, -cam.fx * jx / (t.z() * t.z()), 0, cam.fy / t.z(), -cam.fy * jy / (t.z() * t.z());
    const Eigen::Matrix2d cov = J * W * sigma * W.transpose() * J.transpose() + 0.3 * Eigen::Matrix2d::Identity();
    G g;
    g.depth = t.z(), g.u = cam.fx * t.x() / t.z() + cam.cx, g.v = cam.fy * t.y() / t.z() + cam.cy;
    g.opacity = 1 / (1 + std::exp(-p.opacity[i]));
    g.conic = cov.inverse();
    const Eigen::Vector3d d = (x - centre).normalized();
    for (int ch = 0; ch < 3; ++ch) {
      const double* c = &p.sh[12 * i + 4 * ch];
      g.colour[ch] = std::max(0.0, kShC0 * c[0] + kShC1 * (-d.y() * c[1] + d.z() * c[2] - d.x() * c[3]) + 0.5);
    }
    gs.push_back(g);
    index.push_back(static_cast<int>(gs.size()) - 1);
  }
  std::stable_sort(index.begin(), index.end(), [&](int a, int b) { return gs[a].depth < gs[b].depth; });
  Image img;
  img.rgb.assign(3 * w * h, 0), img.depth.assign(w * h, 0), img.alpha.assign(w * h, 0);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      double T = 1;
      Eigen::Vector3d c = Eigen::Vector3d::Zero();
      double depth = 0;
      for (int k : index) {
        const G& g = gs[k];
        const Eigen::Vector2d d(x + 0.5 - g.u, y + 0.5 - g.v);
        const double power = -0.5 * d.dot(g.conic * d);
        if (power > 0) continue;
        const double alpha = std::min<double>(kSplatMaxAlpha, g.opacity * std::exp(power));
        if (alpha < kSplatMinAlpha) continue;
        if (T * (1 - alpha) < kSplatMinTransmittance) {
          ++img.stopped;
          break;
        }
        c += alpha * T * g.colour, depth += alpha * T * g.depth;
        T *= 1 - alpha;
      }
      for (int ch = 0; ch < 3; ++ch) img.rgb[ch * w * h + y * w + x] = c[ch] + T * bg[ch];
      img.depth[y * w + x] = depth, img.alpha[y * w + x] = 1 - T;
    }
  return img;
}

SplatCamera TestCamera(int w, int h) {
  SplatCamera cam;
  cam.width = w, cam.height = h;
  cam.fx = 0.9 * w, cam.fy = 0.95 * w, cam.cx = 0.52 * w, cam.cy = 0.47 * h;
  // A camera turned a little about y and x, looking at the origin from about z = -4.
  const Eigen::Matrix3d R = (Eigen::AngleAxisd(0.15, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(-0.1, Eigen::Vector3d::UnitX())).toRotationMatrix();
  for (int i = 0; i < 9; ++i) cam.rotation[i] = R(i / 3, i % 3);
  const Eigen::Vector3d c = -4.0 * R.row(2).transpose();
  for (int k = 0; k < 3; ++k) cam.centre[k] = c[k];
  return cam;
}

// n random Gaussians around the origin, of a size that covers a few to a few hundred pixels.
Params RandomParams(int n, unsigned seed, double spread = 0.8, double min_log_scale = -3.2, double max_log_scale = -1.4) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  Params p;
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) p.position.push_back(spread * u(rng));
    for (int k = 0; k < 3; ++k) p.log_scale.push_back(min_log_scale + (max_log_scale - min_log_scale) * (0.5 + 0.5 * u(rng)));
    for (int k = 0; k < 4; ++k) p.rotation.push_back(u(rng) + (k == 0 ? 1.5 : 0));
    p.opacity.push_back(2 * u(rng));
    for (int k = 0; k < 12; ++k) p.sh.push_back((k % 4 == 0 ? 1.0 : 0.4) * u(rng));
  }
  return p;
}

TEST(SplatRasterTest, MatchesABruteForceEvaluationOfEveryGaussianAtEveryPixel) {
  // Sizes that are not multiples of the tile, many overlapping Gaussians (depth order, early stop).
  const SplatCamera cam = TestCamera(83, 61);
  const Params p = RandomParams(400, 7, 0.7, -3.5, -1.2);
  const std::array<float, 3> bg{0.2f, 0.5f, 0.9f};
  const Image ref = Reference(p, cam, bg);
  EXPECT_GT(ref.stopped, 0.05 * ref.alpha.size()) << "the scene should hold pixels that stop early";
  for (FusionIsa isa : IsasThisCpuRuns()) {
    const SplatImage img = Rasterize(ToSplats(p), cam, bg, nullptr, isa);
    double worst_rgb = 0, worst_depth = 0, worst_alpha = 0;
    for (size_t i = 0; i < ref.rgb.size(); ++i) worst_rgb = std::max(worst_rgb, std::abs(img.rgb[i] - ref.rgb[i]));
    for (size_t i = 0; i < ref.depth.size(); ++i) {
      worst_depth = std::max(worst_depth, std::abs(img.depth[i] - ref.depth[i]));
      worst_alpha = std::max(worst_alpha, std::abs(img.alpha[i] - ref.alpha[i]));
    }
    EXPECT_LT(worst_rgb, 2e-4) << "isa " << static_cast<int>(isa);
    EXPECT_LT(worst_depth, 1e-3) << "isa " << static_cast<int>(isa);  // depths are ~4
    EXPECT_LT(worst_alpha, 2e-4) << "isa " << static_cast<int>(isa);
  }
}

TEST(SplatRasterTest, OneGaussianHasTheFootprintOfItsProjectedCovariance) {
  // An isotropic Gaussian of standard deviation s at depth z on the optical axis of a camera at the
  // origin: its image is a 2-D Gaussian of variance (f s / z)^2 + 0.3 px^2 at the principal point.
  SplatCamera cam;
  cam.width = 64, cam.height = 48, cam.fx = cam.fy = 100, cam.cx = 32, cam.cy = 24;
  Params p;
  const double s = 0.05, z = 2, opacity = 0.8;
  p.position = {0, 0, z}, p.log_scale = {std::log(s), std::log(s), std::log(s)}, p.rotation = {1, 0, 0, 0};
  p.opacity = {std::log(opacity / (1 - opacity))};
  p.sh = {0.5 / kShC0, 0, 0, 0, 0, 0, 0, 0, -0.5 / kShC0, 0, 0, 0};  // colour (1, 0.5, 0)
  const SplatImage img = Rasterize(ToSplats(p), cam, {0, 0, 0});
  const double var = std::pow(cam.fx * s / z, 2) + 0.3;
  const int plane = cam.width * cam.height;
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const double dx = x + 0.5 - cam.cx, dy = y + 0.5 - cam.cy;
      double alpha = opacity * std::exp(-0.5 * (dx * dx + dy * dy) / var);
      if (alpha < kSplatMinAlpha) alpha = 0;
      const int i = y * cam.width + x;
      ASSERT_NEAR(img.alpha[i], alpha, 1e-5) << x << "," << y;
      ASSERT_NEAR(img.rgb[i], alpha, 1e-5);
      ASSERT_NEAR(img.rgb[plane + i], 0.5 * alpha, 1e-5);
      ASSERT_NEAR(img.rgb[2 * plane + i], 0, 1e-6);
      ASSERT_NEAR(img.depth[i], z * alpha, 1e-5);
    }
  // Behind the near plane, or turned away: nothing drawn.
  p.position = {0, 0, -z};
  const SplatImage behind = Rasterize(ToSplats(p), cam, {0, 0, 0});
  EXPECT_EQ(*std::max_element(behind.alpha.begin(), behind.alpha.end()), 0.0f);
}

// A Gaussian of pure colour `rgb` (each 0 or 1) at depth z on the optical axis, of scale e^log_scale.
void AddLayer(Params* p, double z, double log_scale, double opacity_logit, const std::array<int, 3>& rgb) {
  p->position.insert(p->position.end(), {0, 0, z});
  p->log_scale.insert(p->log_scale.end(), {log_scale, log_scale, log_scale});
  p->rotation.insert(p->rotation.end(), {1, 0, 0, 0});
  p->opacity.push_back(opacity_logit);
  for (int ch = 0; ch < 3; ++ch) p->sh.insert(p->sh.end(), {(rgb[ch] - 0.5) / kShC0, 0, 0, 0});
}

TEST(SplatRasterTest, NearLayersOccludeFarOnesAndAnOpaqueStackStopsEarly) {
  SplatCamera cam;
  // The principal point on a pixel centre: there every layer's Gaussian is 1, its alpha its opacity.
  cam.width = 32, cam.height = 32, cam.fx = cam.fy = 40, cam.cx = cam.cy = 16.5;
  const int i = 16 * 32 + 16, plane = 32 * 32;
  {
    Params p;  // the far layer first in the arrays
    AddLayer(&p, 3, 0, 0, {0, 0, 1});    // alpha 0.5
    AddLayer(&p, 1, -1, 10, {1, 0, 0});  // alpha clamped to 0.99
    const SplatImage img = Rasterize(ToSplats(p), cam, {0, 1, 0});
    EXPECT_NEAR(img.rgb[i], 0.99, 1e-5);
    EXPECT_NEAR(img.rgb[2 * plane + i], 0.01 * 0.5, 1e-5);
    EXPECT_NEAR(img.rgb[plane + i], 0.01 * 0.5, 1e-5);  // the background through both
    EXPECT_NEAR(img.depth[i], 0.99 * 1 + 0.005 * 3, 1e-5);
    EXPECT_NEAR(img.alpha[i], 0.995, 1e-5);
  }
  {
    // Transmittance 0.01 after the first layer, 0.001 after the second; the third would take it to
    // 1e-5, below kSplatMinTransmittance: the pixel stops before it (else green would be 0.00099).
    Params p;
    AddLayer(&p, 3, 0, 10, {0, 1, 0});
    AddLayer(&p, 2, -0.5, std::log(9.0), {0, 0, 1});  // alpha 0.9
    AddLayer(&p, 1, -1, 10, {1, 0, 0});
    const SplatImage img = Rasterize(ToSplats(p), cam, {0, 0, 0});
    EXPECT_NEAR(img.rgb[i], 0.99, 1e-5);
    EXPECT_NEAR(img.rgb[2 * plane + i], 0.009, 1e-5);
    EXPECT_NEAR(img.rgb[plane + i], 0, 1e-6);
    EXPECT_NEAR(img.alpha[i], 0.999, 1e-5);
  }
}

// L = sum(wc . rgb) + sum(wd . depth) for fixed random weights.
double Loss(const Image& img, const std::vector<double>& wc, const std::vector<double>& wd) {
  double l = 0;
  for (size_t i = 0; i < wc.size(); ++i) l += wc[i] * img.rgb[i];
  for (size_t i = 0; i < wd.size(); ++i) l += wd[i] * img.depth[i];
  return l;
}

TEST(SplatRasterTest, EveryGradientMatchesFp64FiniteDifferences) {
  const SplatCamera cam = TestCamera(40, 33);
  // Few, soft Gaussians: the thresholds (alpha 1/255, the early stop, the 0.99 clamp) are far from
  // the pixels' values, where a finite difference would step over them.
  Params p = RandomParams(6, 11, 0.5, -1.8, -1.1);
  for (double& o : p.opacity) o = std::clamp(o, -1.0, 1.0);
  const std::array<float, 3> bg{0.3f, 0.1f, 0.6f};
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  const int pixels = cam.width * cam.height;
  std::vector<double> wc(3 * pixels), wd(pixels);
  for (double& x : wc) x = u(rng);
  for (double& x : wd) x = 0.3 * u(rng);
  for (FusionIsa isa : IsasThisCpuRuns()) {
    RasterState state;
    const Splats s = ToSplats(p);
    Rasterize(s, cam, bg, &state, isa);
    SplatGrads grads;
    std::vector<float> grad_mean2d;
    RasterizeBackward(s, state, std::vector<float>(wc.begin(), wc.end()), std::vector<float>(wd.begin(), wd.end()), &grads, &grad_mean2d, isa);
    for (int a = 0; a < 5; ++a) {
      std::vector<double>& values = *p.Array(a);
      const std::vector<float>& analytic = Array(grads, a);
      ASSERT_EQ(analytic.size(), values.size());
      double scale = 0;
      for (size_t j = 0; j < values.size(); ++j) {
        const double h = 1e-6, keep = values[j];
        values[j] = keep + h;
        const double up = Loss(Reference(p, cam, bg), wc, wd);
        values[j] = keep - h;
        const double down = Loss(Reference(p, cam, bg), wc, wd);
        values[j] = keep;
        const double numeric = (up - down) / (2 * h);
        scale = std::max(scale, std::abs(numeric));
        EXPECT_NEAR(analytic[j], numeric, 2e-3 * std::max(1.0, std::abs(numeric)))
            << kArrayNames[a] << "[" << j << "] isa " << static_cast<int>(isa);
      }
      EXPECT_GT(scale, 1e-2) << kArrayNames[a] << ": the loss should depend on these parameters";
    }
    double moved = 0;
    for (float g : grad_mean2d) moved += g;
    EXPECT_GT(moved, 0);
  }
}

TEST(SplatRasterTest, BackwardAddsToTheGradientsItIsGivenAndChecksShapes) {
  const SplatCamera cam = TestCamera(20, 20);
  const Splats s = ToSplats(RandomParams(4, 5, 0.3, -1.5, -1.0));
  RasterState state;
  Rasterize(s, cam, {0, 0, 0}, &state);
  const std::vector<float> g(3 * 400, 1.0f);
  SplatGrads once, twice;
  RasterizeBackward(s, state, g, {}, &once);
  RasterizeBackward(s, state, g, {}, &twice);
  RasterizeBackward(s, state, g, {}, &twice);
  for (size_t i = 0; i < once.position.size(); ++i) EXPECT_NEAR(twice.position[i], 2 * once.position[i], 1e-4 * (1 + std::abs(once.position[i])));
  EXPECT_THROW(RasterizeBackward(s, state, std::vector<float>(10), {}, &once), std::invalid_argument);
  Splats broken = s;
  broken.sh.pop_back();
  EXPECT_THROW(Rasterize(broken, cam, {0, 0, 0}), std::invalid_argument);
}

TEST(SplatRasterTest, GradientsDoNotDependOnTheThreadCount) {
  const SplatCamera cam = TestCamera(70, 50);
  const Splats s = ToSplats(RandomParams(300, 9, 0.7, -3.0, -1.5));
  std::vector<float> g(3 * 70 * 50);
  for (size_t i = 0; i < g.size(); ++i) g[i] = std::sin(0.37 * i);
  const int threads = at::get_num_threads();
  SplatGrads with[2];
  for (int k = 0; k < 2; ++k) {
    at::set_num_threads(k == 0 ? 1 : std::max(2, threads));
    RasterState state;
    Rasterize(s, cam, {0, 0, 0}, &state);
    RasterizeBackward(s, state, g, {}, &with[k]);
  }
  at::set_num_threads(threads);
  EXPECT_EQ(with[0].position, with[1].position);
  EXPECT_EQ(with[0].sh, with[1].sh);
  EXPECT_EQ(with[0].log_scale, with[1].log_scale);
}

}  // namespace
}  // namespace sparsenvs
