// The per-Gaussian half of the splat rasteriser (model/splats.h): projection to a 2-D conic and
// colour, and the backward pass from the footprint's gradients to the parameters'.
#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "model/splat_internal.h"
#include "model/splats.h"

namespace sparsenvs {

std::array<double, 9> SplatRotation(const Splats& s, size_t i) {
  double q[4];
  for (int k = 0; k < 4; ++k) q[k] = s.rotation[4 * i + k];
  const double qn = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (!(qn > 0)) return {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const double w = q[0] / qn, x = q[1] / qn, y = q[2] / qn, z = q[3] / qn;
  return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
          2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)};
}

std::array<double, 9> SplatCovariance(const Splats& s, size_t i) {
  const std::array<double, 9> R = SplatRotation(s, i);
  double v[3];
  for (int k = 0; k < 3; ++k) v[k] = std::exp(2.0 * s.log_scale[3 * i + k]);
  std::array<double, 9> cov;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) cov[3 * r + c] = R[3 * r] * v[0] * R[3 * c] + R[3 * r + 1] * v[1] * R[3 * c + 1] + R[3 * r + 2] * v[2] * R[3 * c + 2];
  return cov;
}

namespace splat_detail {

Geometry GaussianGeometry(const Splats& s, size_t i, const SplatCamera& cam) {
  Geometry g;
  const double* W = cam.rotation.data();
  double p[3], d[3];
  for (int k = 0; k < 3; ++k) p[k] = s.position[3 * i + k], d[k] = p[k] - cam.centre[k];
  for (int r = 0; r < 3; ++r) g.t[r] = W[3 * r] * d[0] + W[3 * r + 1] * d[1] + W[3 * r + 2] * d[2];
  const double norm = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  g.dir_norm = norm;
  for (int k = 0; k < 3; ++k) g.dir[k] = norm > 0 ? d[k] / norm : 0;
  // The normalised quaternion (kept for the backward pass) and its rotation.
  double q[4];
  for (int k = 0; k < 4; ++k) q[k] = s.rotation[4 * i + k];
  const double qn = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  g.q_norm = qn > 0 ? qn : 1;
  if (!(qn > 0)) q[0] = 1, q[1] = q[2] = q[3] = 0;
  else
    for (double& x : q) x /= qn;
  for (int k = 0; k < 4; ++k) g.q[k] = q[k];
  const std::array<double, 9> R = SplatRotation(s, i);
  std::copy(R.begin(), R.end(), g.R);
  for (int k = 0; k < 3; ++k) g.scale[k] = std::exp(static_cast<double>(s.log_scale[3 * i + k]));
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) g.M[3 * r + c] = R[3 * r + c] * g.scale[c];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) {
      double sum = 0;
      for (int k = 0; k < 3; ++k) sum += g.M[3 * r + k] * g.M[3 * c + k];
      g.sigma3[3 * r + c] = sum;
    }
  const double tz = g.t[2];
  g.in_front = tz >= cam.near;
  if (!g.in_front) return g;
  // The Jacobian of the perspective projection at the centre, its x/z and y/z held within 1.3 times
  // the view's extent (so that Gaussians far outside the view do not blow up).
  const double lo_x = -1.3 * cam.cx / cam.fx, hi_x = 1.3 * (cam.width - cam.cx) / cam.fx;
  const double lo_y = -1.3 * cam.cy / cam.fy, hi_y = 1.3 * (cam.height - cam.cy) / cam.fy;
  const double rx = g.t[0] / tz, ry = g.t[1] / tz;
  g.clip_x = rx < lo_x || rx > hi_x, g.clip_y = ry < lo_y || ry > hi_y;
  g.jx = std::clamp(rx, lo_x, hi_x) * tz, g.jy = std::clamp(ry, lo_y, hi_y) * tz;
  const double J[6] = {cam.fx / tz, 0, -cam.fx * g.jx / (tz * tz), 0, cam.fy / tz, -cam.fy * g.jy / (tz * tz)};
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 3; ++c) g.T[3 * r + c] = J[3 * r] * W[c] + J[3 * r + 1] * W[3 + c] + J[3 * r + 2] * W[6 + c];
  double TS[6];
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 3; ++c) TS[3 * r + c] = g.T[3 * r] * g.sigma3[c] + g.T[3 * r + 1] * g.sigma3[3 + c] + g.T[3 * r + 2] * g.sigma3[6 + c];
  double S2[4];
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 2; ++c) S2[2 * r + c] = TS[3 * r] * g.T[3 * c] + TS[3 * r + 1] * g.T[3 * c + 1] + TS[3 * r + 2] * g.T[3 * c + 2];
  g.A = S2[0] + kDilation, g.B = 0.5 * (S2[1] + S2[2]), g.C = S2[3] + kDilation;
  g.u = cam.fx * g.t[0] / tz + cam.cx, g.v = cam.fy * g.t[1] / tz + cam.cy;
  return g;
}

}  // namespace splat_detail

using namespace splat_detail;

ProjectedSplats ProjectSplats(const Splats& s, const SplatCamera& cam) {
  s.CheckShapes();
  const int64_t n = static_cast<int64_t>(s.size());
  ProjectedSplats p;
  for (std::vector<float>* a : {&p.u, &p.v, &p.conic_a, &p.conic_b, &p.conic_c, &p.opacity, &p.depth, &p.r, &p.g, &p.b, &p.ext_x, &p.ext_y})
    a->assign(n, 0);
  p.clamped.assign(n, 0);
  p.rect.assign(4 * n, 0);
  const int tiles_x = (cam.width + kSplatTile - 1) / kSplatTile, tiles_y = (cam.height + kSplatTile - 1) / kSplatTile;
  at::parallel_for(0, n, 1024, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const Geometry g = GaussianGeometry(s, i, cam);
      if (!g.in_front) continue;
      const double det = g.A * g.C - g.B * g.B;
      const double sigma = 1 / (1 + std::exp(-static_cast<double>(s.opacity[i])));
      // alpha >= kSplatMinAlpha only where d^T Sigma^-1 d <= k^2: inside the box of that ellipse.
      const double k2 = 2 * std::log(sigma / kSplatMinAlpha);
      if (!(det > 0) || !(k2 > 0) || !std::isfinite(g.u) || !std::isfinite(g.v)) continue;
      const double k = std::sqrt(k2) * 1.001 + 1e-3;
      const double ex = k * std::sqrt(g.A), ey = k * std::sqrt(g.C);
      const int x0 = std::max(0.0, std::floor((g.u - ex) / kSplatTile)), x1 = std::min<double>(tiles_x, std::floor((g.u + ex) / kSplatTile) + 1);
      const int y0 = std::max(0.0, std::floor((g.v - ey) / kSplatTile)), y1 = std::min<double>(tiles_y, std::floor((g.v + ey) / kSplatTile) + 1);
      if (x0 >= x1 || y0 >= y1) continue;
      p.rect[4 * i] = x0, p.rect[4 * i + 1] = y0, p.rect[4 * i + 2] = x1, p.rect[4 * i + 3] = y1;
      p.u[i] = g.u, p.v[i] = g.v, p.ext_x[i] = ex, p.ext_y[i] = ey;
      p.conic_a[i] = g.C / det, p.conic_b[i] = -g.B / det, p.conic_c[i] = g.A / det;
      p.opacity[i] = sigma;
      p.depth[i] = g.t[2];
      const float* sh = &s.sh[3 * kSplatShCoefficients * i];
      float* out[3] = {&p.r[i], &p.g[i], &p.b[i]};
      for (int ch = 0; ch < 3; ++ch) {
        const float* c = sh + kSplatShCoefficients * ch;
        const double value = kShC0 * c[0] + kShC1 * (-g.dir[1] * c[1] + g.dir[2] * c[2] - g.dir[0] * c[3]) + 0.5;
        if (value < 0) p.clamped[i] |= 1 << ch;
        *out[ch] = std::max(0.0, value);
      }
    }
  });
  return p;
}

namespace splat_detail {

void ProjectionBackward(const Splats& s, const SplatCamera& cam, const FootprintGrads& fg, SplatGrads* out) {
  const int64_t n = static_cast<int64_t>(s.size());
  const double* W = cam.rotation.data();
  at::parallel_for(0, n, 1024, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const float* f = &fg.values[kFootprintGrads * i];
      bool any = false;
      for (int k = 0; k < kFootprintGrads; ++k) any |= f[k] != 0;
      if (!any) continue;
      const Geometry g = GaussianGeometry(s, i, cam);
      const double gu = f[kGradU], gv = f[kGradV], ga = f[kGradA], gb = f[kGradB], gc = f[kGradC];
      const double sigma = 1 / (1 + std::exp(-static_cast<double>(s.opacity[i])));
      out->opacity[i] += f[kGradOpacity] * sigma * (1 - sigma);
      // Colour: spherical harmonics of the direction.
      const float* sh = &s.sh[3 * kSplatShCoefficients * i];
      float* gsh = &out->sh[3 * kSplatShCoefficients * i];
      double gdir[3] = {0, 0, 0};
      for (int ch = 0; ch < 3; ++ch) {
        const double gcol = f[kGradR + ch];
        const double value = kShC0 * sh[4 * ch] + kShC1 * (-g.dir[1] * sh[4 * ch + 1] + g.dir[2] * sh[4 * ch + 2] - g.dir[0] * sh[4 * ch + 3]) + 0.5;
        if (value < 0 || gcol == 0) continue;
        gsh[4 * ch] += gcol * kShC0;
        gsh[4 * ch + 1] += gcol * kShC1 * -g.dir[1];
        gsh[4 * ch + 2] += gcol * kShC1 * g.dir[2];
        gsh[4 * ch + 3] += gcol * kShC1 * -g.dir[0];
        gdir[0] += gcol * kShC1 * -sh[4 * ch + 3];
        gdir[1] += gcol * kShC1 * -sh[4 * ch + 1];
        gdir[2] += gcol * kShC1 * sh[4 * ch + 2];
      }
      double gp[3] = {0, 0, 0};
      if (g.dir_norm > 0) {
        const double dot = gdir[0] * g.dir[0] + gdir[1] * g.dir[1] + gdir[2] * g.dir[2];
        for (int k = 0; k < 3; ++k) gp[k] += (gdir[k] - g.dir[k] * dot) / g.dir_norm;
      }
      if (g.in_front) {
        // Conic [[a, b], [b, c]] = Sigma2^-1: dL/dSigma2 = -Q G Q with G the conic's symmetric gradient.
        const double det = g.A * g.C - g.B * g.B;
        const double Q[4] = {g.C / det, -g.B / det, -g.B / det, g.A / det};
        const double G[4] = {ga, gb / 2, gb / 2, gc};
        double QG[4], G2[4];
        for (int r = 0; r < 2; ++r)
          for (int c = 0; c < 2; ++c) QG[2 * r + c] = Q[2 * r] * G[c] + Q[2 * r + 1] * G[2 + c];
        for (int r = 0; r < 2; ++r)
          for (int c = 0; c < 2; ++c) G2[2 * r + c] = -(QG[2 * r] * Q[c] + QG[2 * r + 1] * Q[2 + c]);
        // Sigma2 = T Sigma3 T^T + dilation: dL/dSigma3 = T^T G2 T, dL/dT = 2 G2 T Sigma3.
        double G2T[6], gS3[9], gT[6], TS[6];
        for (int r = 0; r < 2; ++r)
          for (int c = 0; c < 3; ++c) G2T[3 * r + c] = G2[2 * r] * g.T[c] + G2[2 * r + 1] * g.T[3 + c];
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < 3; ++c) gS3[3 * r + c] = g.T[r] * G2T[c] + g.T[3 + r] * G2T[3 + c];
        for (int r = 0; r < 2; ++r)
          for (int c = 0; c < 3; ++c) TS[3 * r + c] = g.T[3 * r] * g.sigma3[c] + g.T[3 * r + 1] * g.sigma3[3 + c] + g.T[3 * r + 2] * g.sigma3[6 + c];
        for (int r = 0; r < 2; ++r)
          for (int c = 0; c < 3; ++c) gT[3 * r + c] = 2 * (G2[2 * r] * TS[c] + G2[2 * r + 1] * TS[3 + c]);
        // T = J W: dL/dJ = dL/dT W^T.
        double gJ[6];
        for (int r = 0; r < 2; ++r)
          for (int c = 0; c < 3; ++c) gJ[3 * r + c] = gT[3 * r] * W[3 * c] + gT[3 * r + 1] * W[3 * c + 1] + gT[3 * r + 2] * W[3 * c + 2];
        const double tz = g.t[2], tz2 = tz * tz, tz3 = tz2 * tz;
        double gt[3] = {0, 0, 0};
        // J00 = fx/z, J02 = -fx jx/z^2 with jx = x (or, clamped, L z), likewise for y.
        gt[2] += -gJ[0] * cam.fx / tz2 - gJ[4] * cam.fy / tz2;
        if (g.clip_x) gt[2] += gJ[2] * cam.fx * g.jx / tz3;
        else gt[0] += -gJ[2] * cam.fx / tz2, gt[2] += 2 * gJ[2] * cam.fx * g.jx / tz3;
        if (g.clip_y) gt[2] += gJ[5] * cam.fy * g.jy / tz3;
        else gt[1] += -gJ[5] * cam.fy / tz2, gt[2] += 2 * gJ[5] * cam.fy * g.jy / tz3;
        // The centre u = fx x/z + cx, v = fy y/z + cy, and the depth z.
        gt[0] += gu * cam.fx / tz, gt[1] += gv * cam.fy / tz;
        gt[2] += -gu * cam.fx * g.t[0] / tz2 - gv * cam.fy * g.t[1] / tz2 + f[kGradDepth];
        // t = W (p - centre).
        for (int k = 0; k < 3; ++k) gp[k] += W[k] * gt[0] + W[3 + k] * gt[1] + W[6 + k] * gt[2];
        // Sigma3 = M M^T with M = R diag(scale): dL/dM = 2 gS3 M.
        double gM[9], gR[9];
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < 3; ++c) {
            double sum = 0;
            for (int k = 0; k < 3; ++k) sum += (gS3[3 * r + k] + gS3[3 * k + r]) * g.M[3 * k + c];
            gM[3 * r + c] = sum;  // (gS3 + gS3^T) M, gS3 symmetric up to rounding
          }
        for (int c = 0; c < 3; ++c) {
          double gs = 0;
          for (int r = 0; r < 3; ++r) gs += gM[3 * r + c] * g.R[3 * r + c], gR[3 * r + c] = gM[3 * r + c] * g.scale[c];
          out->log_scale[3 * i + c] += gs * g.scale[c];
        }
        const double w = g.q[0], x = g.q[1], y = g.q[2], z = g.q[3];
        const double gq[4] = {
            2 * (-z * gR[1] + y * gR[2] + z * gR[3] - x * gR[5] - y * gR[6] + x * gR[7]),
            2 * (y * gR[1] + z * gR[2] + y * gR[3] - 2 * x * gR[4] - w * gR[5] + z * gR[6] + w * gR[7] - 2 * x * gR[8]),
            2 * (-2 * y * gR[0] + x * gR[1] + w * gR[2] + x * gR[3] + z * gR[5] - w * gR[6] + z * gR[7] - 2 * y * gR[8]),
            2 * (-2 * z * gR[0] - w * gR[1] + x * gR[2] + w * gR[3] - 2 * z * gR[4] + y * gR[5] + x * gR[6] + y * gR[7])};
        const double dot = gq[0] * w + gq[1] * x + gq[2] * y + gq[3] * z;
        for (int k = 0; k < 4; ++k) out->rotation[4 * i + k] += (gq[k] - g.q[k] * dot) / g.q_norm;
      }
      for (int k = 0; k < 3; ++k) out->position[3 * i + k] += gp[k];
    }
  });
}

}  // namespace splat_detail
}  // namespace sparsenvs
