// The per-pixel half of the splat rasteriser (model/splats.h): tiles, depth order, front-to-back
// compositing with early stop, and its backward pass, on 16-float vectors (one tile row at a time).
#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include "model/fused_simd.h"
#include "model/splat_internal.h"
#include "model/splats.h"

namespace sparsenvs {
namespace {

using fused::I16;
using fused::Load;
using fused::Splat;
using fused::Sum;
using fused::V16;
using namespace splat_detail;

static_assert(kSplatTile == 16, "a tile row is one 16-float vector");

SPARSENVS_INLINE bool Any(I16 m) {
  int any = 0;
  for (int i = 0; i < 16; ++i) any |= m[i];
  return any != 0;
}
SPARSENVS_INLINE V16 Masked(I16 m, V16 x) { return m ? x : Splat(0.0f); }

struct Tiles {
  const ProjectedSplats* p = nullptr;
  const RasterState* s = nullptr;
  int width = 0, height = 0;
};

// The tile's rows [first, last] that a Gaussian can reach (alpha >= kSplatMinAlpha).
SPARSENVS_INLINE void RowRange(const ProjectedSplats& p, int k, int py0, int rows, int* first, int* last) {
  *first = std::max(0, static_cast<int>(std::ceil(p.v[k] - p.ext_y[k] - 0.5f)) - py0);
  *last = std::min(rows - 1, static_cast<int>(std::floor(p.v[k] + p.ext_y[k] - 0.5f)) - py0);
}

SPARSENVS_INLINE V16 Lanes() {
  V16 x;
  for (int i = 0; i < 16; ++i) x[i] = static_cast<float>(i);
  return x;
}

struct ForwardOut {
  float* rgb;
  float* depth;
  float* alpha;
  int* last;
  float* transmittance;
  std::array<float, 3> background;
};

SPARSENVS_INLINE void ForwardTile(const Tiles& t, const ForwardOut& o, int64_t tile) {
  const ProjectedSplats& p = *t.p;
  const RasterState& s = *t.s;
  const int px0 = static_cast<int>(tile % s.tiles_x) * kSplatTile, py0 = static_cast<int>(tile / s.tiles_x) * kSplatTile;
  const int rows = std::min(kSplatTile, t.height - py0), cols = std::min(kSplatTile, t.width - px0);
  const V16 xs = Lanes() + (px0 + 0.5f);
  const I16 col_ok = Lanes() < static_cast<float>(cols);
  V16 T[kSplatTile], R[kSplatTile], G[kSplatTile], B[kSplatTile], D[kSplatTile];
  I16 last[kSplatTile], live[kSplatTile];
  bool row_live[kSplatTile];
  int live_rows = rows;
  for (int r = 0; r < kSplatTile; ++r) {
    T[r] = Splat(1.0f), R[r] = G[r] = B[r] = D[r] = Splat(0.0f);
    last[r] = I16{} + 0, live[r] = col_ok, row_live[r] = r < rows;
  }
  const int64_t begin = s.tile_begin[tile], end = s.tile_begin[tile + 1];
  for (int64_t n = begin; n < end && live_rows > 0; ++n) {
    const int k = s.tile_splats[n];
    int first_row, last_row;
    RowRange(p, k, py0, rows, &first_row, &last_row);
    const float u = p.u[k], v = p.v[k], a = p.conic_a[k], b = p.conic_b[k], c = p.conic_c[k], op = p.opacity[k];
    const V16 dx = xs - u;
    const V16 adx2 = -0.5f * a * dx * dx;
    for (int r = first_row; r <= last_row; ++r) {
      if (!row_live[r]) continue;
      const float dy = py0 + r + 0.5f - v;
      const V16 power = adx2 - (0.5f * c * dy * dy) - b * dy * dx;
      V16 alpha = op * fused::Exp(power);
      alpha = alpha > kSplatMaxAlpha ? Splat(kSplatMaxAlpha) : alpha;
      const I16 valid = live[r] & (power <= 0.0f) & (alpha >= kSplatMinAlpha);
      if (!Any(valid)) continue;
      const V16 next = T[r] * (1.0f - alpha);
      const I16 stop = valid & (next < kSplatMinTransmittance);
      const I16 take = valid & ~stop;
      const V16 w = Masked(take, alpha * T[r]);
      R[r] += w * p.r[k], G[r] += w * p.g[k], B[r] += w * p.b[k], D[r] += w * p.depth[k];
      T[r] = take ? next : T[r];
      last[r] = take ? I16{} + static_cast<int>(n - begin + 1) : last[r];
      if (Any(stop)) {
        live[r] &= ~stop;
        if (!Any(live[r])) row_live[r] = false, --live_rows;
      }
    }
  }
  const int64_t plane = static_cast<int64_t>(t.width) * t.height;
  for (int r = 0; r < rows; ++r)
    for (int x = 0; x < cols; ++x) {
      const int64_t i = static_cast<int64_t>(py0 + r) * t.width + px0 + x;
      o.rgb[i] = R[r][x] + T[r][x] * o.background[0];
      o.rgb[plane + i] = G[r][x] + T[r][x] * o.background[1];
      o.rgb[2 * plane + i] = B[r][x] + T[r][x] * o.background[2];
      o.depth[i] = D[r][x], o.alpha[i] = 1 - T[r][x];
      o.last[i] = last[r][x], o.transmittance[i] = T[r][x];
    }
}

struct BackwardIo {
  const float* grad_rgb;    // [3,H,W] or null
  const float* grad_depth;  // [H,W] or null
  float* out;               // [tile list entries, kFootprintGrads]: each entry's share, summed per Gaussian afterwards
};

SPARSENVS_INLINE V16 LoadRow(const float* plane, int64_t i, int cols) {
  V16 x = Splat(0.0f);
  if (plane)
    for (int c = 0; c < cols; ++c) x[c] = plane[i + c];
  return x;
}

SPARSENVS_INLINE void BackwardTile(const Tiles& t, const BackwardIo& io, int64_t tile) {
  const ProjectedSplats& p = *t.p;
  const RasterState& s = *t.s;
  const int px0 = static_cast<int>(tile % s.tiles_x) * kSplatTile, py0 = static_cast<int>(tile / s.tiles_x) * kSplatTile;
  const int rows = std::min(kSplatTile, t.height - py0), cols = std::min(kSplatTile, t.width - px0);
  const int64_t plane = static_cast<int64_t>(t.width) * t.height;
  const V16 xs = Lanes() + (px0 + 0.5f);
  V16 T[kSplatTile], gR[kSplatTile], gG[kSplatTile], gB[kSplatTile], gD[kSplatTile];
  V16 bR[kSplatTile], bG[kSplatTile], bB[kSplatTile], bD[kSplatTile];  // what lies behind, absolute
  I16 last[kSplatTile];
  int most = 0;
  for (int r = 0; r < kSplatTile; ++r) {
    T[r] = Splat(1.0f), last[r] = I16{} + 0;
    gR[r] = gG[r] = gB[r] = gD[r] = bR[r] = bG[r] = bB[r] = bD[r] = Splat(0.0f);
    if (r >= rows) continue;
    const int64_t i = static_cast<int64_t>(py0 + r) * t.width + px0;
    for (int c = 0; c < cols; ++c) T[r][c] = s.transmittance[i + c], last[r][c] = s.last[i + c], most = std::max(most, s.last[i + c]);
    const float* g = io.grad_rgb;
    gR[r] = LoadRow(g, i, cols), gG[r] = LoadRow(g ? g + plane : nullptr, i, cols), gB[r] = LoadRow(g ? g + 2 * plane : nullptr, i, cols);
    gD[r] = LoadRow(io.grad_depth, i, cols);
    bR[r] = T[r] * s.background[0], bG[r] = T[r] * s.background[1], bB[r] = T[r] * s.background[2];
  }
  const int64_t begin = s.tile_begin[tile];
  for (int n = most - 1; n >= 0; --n) {
    const int k = s.tile_splats[begin + n];
    int first_row, last_row;
    RowRange(p, k, py0, rows, &first_row, &last_row);
    const float u = p.u[k], v = p.v[k], a = p.conic_a[k], b = p.conic_b[k], c = p.conic_c[k], op = p.opacity[k];
    const float cr = p.r[k], cg = p.g[k], cb = p.b[k], z = p.depth[k];
    const V16 dx = xs - u;
    V16 su = Splat(0.0f), sv = su, sa = su, sb = su, sc = su, sop = su, sr = su, sg = su, sbl = su, sz = su;
    bool touched = false;
    for (int r = first_row; r <= last_row; ++r) {
      const I16 in = (I16{} + n) < last[r];
      if (!Any(in)) continue;
      const float dy = py0 + r + 0.5f - v;
      const V16 power = -0.5f * a * dx * dx - (0.5f * c * dy * dy) - b * dy * dx;
      const V16 gauss = fused::Exp(power);
      const V16 raw = op * gauss;
      const V16 alpha = raw > kSplatMaxAlpha ? Splat(kSplatMaxAlpha) : raw;
      const I16 valid = in & (power <= 0.0f) & (alpha >= kSplatMinAlpha);
      if (!Any(valid)) continue;
      touched = true;
      const V16 inv = 1.0f / (1.0f - alpha);
      const V16 before = Masked(valid, T[r] * inv);  // transmittance in front of this Gaussian
      const V16 w = alpha * before;
      sr += gR[r] * w, sg += gG[r] * w, sbl += gB[r] * w, sz += gD[r] * w;
      V16 g_alpha = gR[r] * (cr * before - bR[r] * inv) + gG[r] * (cg * before - bG[r] * inv) + gB[r] * (cb * before - bB[r] * inv) +
                    gD[r] * (z * before - bD[r] * inv);
      bR[r] += w * cr, bG[r] += w * cg, bB[r] += w * cb, bD[r] += w * z;
      T[r] = valid ? before : T[r];
      g_alpha = Masked(valid & (raw < kSplatMaxAlpha), g_alpha);
      sop += g_alpha * gauss;
      const V16 g_power = g_alpha * raw;
      sa += g_power * (-0.5f * dx * dx), sb += g_power * (-dy * dx), sc += g_power * (-0.5f * dy * dy);
      su += g_power * (a * dx + b * dy), sv += g_power * (b * dx + c * dy);
    }
    if (!touched) continue;
    float* o = io.out + static_cast<int64_t>(kFootprintGrads) * (begin + n);
    o[kGradU] = Sum(su), o[kGradV] = Sum(sv), o[kGradA] = Sum(sa), o[kGradB] = Sum(sb), o[kGradC] = Sum(sc);
    o[kGradOpacity] = Sum(sop), o[kGradR] = Sum(sr), o[kGradG] = Sum(sg), o[kGradBlue] = Sum(sbl), o[kGradDepth] = Sum(sz);
  }
}

// One copy per instruction set: the helpers above are inlined into each.
SPARSENVS_AVX512 void ForwardAvx512(const Tiles& t, const ForwardOut& o, int64_t tile) { ForwardTile(t, o, tile); }
SPARSENVS_AVX2 void ForwardAvx2(const Tiles& t, const ForwardOut& o, int64_t tile) { ForwardTile(t, o, tile); }
void ForwardBaseline(const Tiles& t, const ForwardOut& o, int64_t tile) { ForwardTile(t, o, tile); }
SPARSENVS_AVX512 void BackwardAvx512(const Tiles& t, const BackwardIo& io, int64_t tile) { BackwardTile(t, io, tile); }
SPARSENVS_AVX2 void BackwardAvx2(const Tiles& t, const BackwardIo& io, int64_t tile) { BackwardTile(t, io, tile); }
void BackwardBaseline(const Tiles& t, const BackwardIo& io, int64_t tile) { BackwardTile(t, io, tile); }

// Runs work(worker, tile) over every tile, the workers taking the next tile as they finish one
// (tiles differ in cost by orders of magnitude); work must not depend on which worker runs it.
template <typename Work>
void OverTiles(int64_t tiles, int workers, Work&& work) {
  std::atomic<int64_t> next{0};
  at::parallel_for(0, workers, 1, [&](int64_t b, int64_t e) {
    for (int64_t worker = b; worker < e; ++worker)
      for (int64_t tile; (tile = next.fetch_add(1)) < tiles;) work(static_cast<int>(worker), tile);
  });
}

// The visible Gaussians in front-to-back order (ties by index), appended to each tile they reach.
void BinTiles(RasterState* s) {
  const ProjectedSplats& p = s->projected;
  const int64_t n = static_cast<int64_t>(p.opacity.size());
  std::vector<int> order;
  order.reserve(n);
  for (int64_t i = 0; i < n; ++i)
    if (p.rect[4 * i] < p.rect[4 * i + 2]) order.push_back(static_cast<int>(i));
  std::stable_sort(order.begin(), order.end(), [&](int i, int j) { return p.depth[i] < p.depth[j]; });
  const int64_t tiles = static_cast<int64_t>(s->tiles_x) * s->tiles_y;
  s->tile_begin.assign(tiles + 1, 0);
  for (int i : order)
    for (int y = p.rect[4 * i + 1]; y < p.rect[4 * i + 3]; ++y)
      for (int x = p.rect[4 * i]; x < p.rect[4 * i + 2]; ++x) ++s->tile_begin[static_cast<int64_t>(y) * s->tiles_x + x + 1];
  std::partial_sum(s->tile_begin.begin(), s->tile_begin.end(), s->tile_begin.begin());
  s->tile_splats.assign(s->tile_begin.back(), 0);
  std::vector<int64_t> fill(s->tile_begin.begin(), s->tile_begin.end() - 1);
  for (int i : order)
    for (int y = p.rect[4 * i + 1]; y < p.rect[4 * i + 3]; ++y)
      for (int x = p.rect[4 * i]; x < p.rect[4 * i + 2]; ++x) s->tile_splats[fill[static_cast<int64_t>(y) * s->tiles_x + x]++] = i;
}

}  // namespace

SplatImage Rasterize(const Splats& splats, const SplatCamera& camera, const std::array<float, 3>& background, RasterState* keep,
                     FusionIsa isa) {
  fused::CheckIsa(isa);
  if (camera.width <= 0 || camera.height <= 0) throw std::invalid_argument("Rasterize: the camera has no pixels");
  RasterState local;
  RasterState& s = keep ? *keep : local;
  s.camera = camera;
  s.background = background;
  s.projected = ProjectSplats(splats, camera);
  s.tiles_x = (camera.width + kSplatTile - 1) / kSplatTile, s.tiles_y = (camera.height + kSplatTile - 1) / kSplatTile;
  BinTiles(&s);
  const int64_t pixels = static_cast<int64_t>(camera.width) * camera.height;
  SplatImage image;
  image.width = camera.width, image.height = camera.height;
  image.rgb.assign(3 * pixels, 0), image.depth.assign(pixels, 0), image.alpha.assign(pixels, 0);
  s.last.assign(pixels, 0), s.transmittance.assign(pixels, 1);
  const Tiles t{&s.projected, &s, camera.width, camera.height};
  const ForwardOut o{image.rgb.data(), image.depth.data(), image.alpha.data(), s.last.data(), s.transmittance.data(), background};
  auto run = isa == FusionIsa::kAvx512 ? ForwardAvx512 : isa == FusionIsa::kAvx2 ? ForwardAvx2 : ForwardBaseline;
  OverTiles(static_cast<int64_t>(s.tiles_x) * s.tiles_y, at::get_num_threads(), [&](int, int64_t tile) { run(t, o, tile); });
  return image;
}

void RasterizeBackward(const Splats& splats, const RasterState& s, const std::vector<float>& grad_rgb,
                       const std::vector<float>& grad_depth, SplatGrads* grads, std::vector<float>* grad_mean2d, FusionIsa isa) {
  fused::CheckIsa(isa);
  splats.CheckShapes();
  const size_t n = splats.size();
  const int64_t pixels = static_cast<int64_t>(s.camera.width) * s.camera.height;
  if (s.projected.opacity.size() != n) throw std::invalid_argument("RasterizeBackward: the state is of another set of Gaussians");
  if (!grad_rgb.empty() && static_cast<int64_t>(grad_rgb.size()) != 3 * pixels)
    throw std::invalid_argument("RasterizeBackward: grad_rgb is not [3,H,W]");
  if (!grad_depth.empty() && static_cast<int64_t>(grad_depth.size()) != pixels)
    throw std::invalid_argument("RasterizeBackward: grad_depth is not [H,W]");
  if (grads->size() != n) grads->Resize(n);
  // Each tile writes its share of each Gaussian's gradients to its own list entries; the shares are
  // then summed in tile order, so that the result does not depend on the threads or their timing (a
  // resumed fit repeats the unbroken one exactly).
  std::vector<float> shares(kFootprintGrads * s.tile_splats.size(), 0.0f);
  const Tiles t{&s.projected, &s, s.camera.width, s.camera.height};
  auto run = isa == FusionIsa::kAvx512 ? BackwardAvx512 : isa == FusionIsa::kAvx2 ? BackwardAvx2 : BackwardBaseline;
  const BackwardIo io{grad_rgb.empty() ? nullptr : grad_rgb.data(), grad_depth.empty() ? nullptr : grad_depth.data(), shares.data()};
  OverTiles(static_cast<int64_t>(s.tiles_x) * s.tiles_y, at::get_num_threads(), [&](int, int64_t tile) { run(t, io, tile); });
  FootprintGrads total;
  total.values.assign(kFootprintGrads * n, 0.0f);
  for (size_t e = 0; e < s.tile_splats.size(); ++e) {
    float* to = &total.values[static_cast<size_t>(kFootprintGrads) * s.tile_splats[e]];
    const float* from = &shares[kFootprintGrads * e];
    for (int k = 0; k < kFootprintGrads; ++k) to[k] += from[k];
  }
  if (grad_mean2d) {
    if (grad_mean2d->size() != n) grad_mean2d->assign(n, 0.0f);
    for (size_t i = 0; i < n; ++i) (*grad_mean2d)[i] += std::hypot(total.values[kFootprintGrads * i + kGradU], total.values[kFootprintGrads * i + kGradV]);
  }
  ProjectionBackward(splats, s.camera, total, grads);
}

}  // namespace sparsenvs
