// The fused colour and density heads (FusedColourBlend, FusedDensity): the network's per-sample
// MLPs and its attention along the ray, vectorised as the view fusion is (model/fused_simd.h).
#include "model/fused_kernels.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <stdexcept>

#include "model/fused_simd.h"

namespace sparsenvs {
namespace {

using namespace fused;  // the kernels' shared helpers

// The colour head's weights laid out for Product.
struct PackedColour {
  int64_t d = 0, views = 0, hidden = 0;
  bool colours = false;
  std::vector<float> view_t, sample_t, bias, delta_t, colour_t, stats_t, mid_t, mid_b, out_w;
  float out_b = 0;
};

struct ColourPointers {
  const float* f = nullptr;        // [M*V,d]
  const float* mean_var = nullptr; // [M,2d]
  const float* colour_rows = nullptr, *stats = nullptr;
  const bool* ignore = nullptr;    // [M,V]
  const float* colours = nullptr;  // [M,V,3]
  const float* points = nullptr, *directions = nullptr;  // [M,3]
  const float* centres = nullptr;  // [V,3]
  float* rgb = nullptr;            // [M,3]
  int64_t samples = 0;
};

struct ColourScratch {
  float hidden[kBlockSamples * kMaxViews * 64], hidden2[kBlockSamples * kMaxViews * 64];
  float delta[kBlockSamples * kMaxViews * 4], logits[kBlockSamples * kMaxViews + 16], per_sample[kBlockSamples * 64];
};

// A 3-vector over its length, as torch's normalize (the length at least 1e-12).
SPARSENVS_INLINE void Unit(const float* x, float* out) {
  const float length = std::max(std::sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]), 1e-12f);
  for (int c = 0; c < 3; ++c) out[c] = x[c] / length;
}

SPARSENVS_INLINE void ColourBlock(const PackedColour& w, const ColourPointers& p, int64_t first, int64_t count, ColourScratch& s) {
  const int64_t v = w.views, d = w.d, h = w.hidden, rows = count * v;
  ProductOfWidth(h, p.mean_var + first * 2 * d, count, 2 * d, 2 * d, w.sample_t.data(), w.bias.data(), s.per_sample, false);
  if (w.colours) ProductOfWidth(h, p.stats + first * 6, count, 6, 6, w.stats_t.data(), nullptr, s.per_sample, true);
  // delta_d: the target ray's direction less the direction from each source to the sample, and their dot product.
  for (int64_t m = 0; m < count; ++m) {
    float target[3], to_sample[3], source[3];
    Unit(p.directions + (first + m) * 3, target);
    for (int64_t j = 0; j < v; ++j) {
      for (int c = 0; c < 3; ++c) to_sample[c] = p.points[(first + m) * 3 + c] - p.centres[j * 3 + c];
      Unit(to_sample, source);
      float* delta = s.delta + (m * v + j) * 4;
      for (int c = 0; c < 3; ++c) delta[c] = target[c] - source[c];
      delta[3] = target[0] * source[0] + target[1] * source[1] + target[2] * source[2];
    }
  }
  ProductOfWidth(h, p.f + first * v * d, rows, d, d, w.view_t.data(), nullptr, s.hidden, false);
  ProductOfWidth(h, s.delta, rows, 4, 4, w.delta_t.data(), nullptr, s.hidden, true);
  if (w.colours) ProductOfWidth(h, p.colour_rows + first * v * 3, rows, 3, 3, w.colour_t.data(), nullptr, s.hidden, true);
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t c = 0; c < h; c += 16) Store(s.hidden + r * h + c, Load(s.hidden + r * h + c) + Load(s.per_sample + (r / v) * h + c));
  Relu(s.hidden, rows * h);
  HiddenLayer(s.hidden, rows, h, w.mid_t.data(), w.mid_b.data(), h, s.hidden2);
  for (int64_t r = 0; r < rows; ++r) s.logits[r] = Dot(s.hidden2 + r * h, w.out_w.data(), h) + w.out_b;
  // The softmax over the views that see the sample: shifted by their largest logit, exponentiated
  // 16 at a time, the others left out.
  for (int64_t m = 0; m < count; ++m) {
    const bool* ignore = p.ignore + (first + m) * v;
    float top = -INFINITY;
    for (int64_t j = 0; j < v; ++j)
      if (!ignore[j]) top = std::max(top, s.logits[m * v + j]);
    for (int64_t j = 0; j < v; ++j) s.logits[m * v + j] = ignore[j] ? 0.0f : s.logits[m * v + j] - top;
  }
  for (int64_t i = 0; i < rows; i += 16) Store(s.logits + i, Exp(Load(s.logits + i)));
  for (int64_t m = 0; m < count; ++m) {
    const bool* ignore = p.ignore + (first + m) * v;
    const float* colours = p.colours + (first + m) * v * 3;
    float total = 0, rgb[3] = {0, 0, 0};
    for (int64_t j = 0; j < v; ++j) {
      if (ignore[j]) continue;
      const float e = s.logits[m * v + j];
      total += e;
      for (int c = 0; c < 3; ++c) rgb[c] += e * colours[j * 3 + c];
    }
    float* out = p.rgb + (first + m) * 3;
    for (int c = 0; c < 3; ++c) out[c] = total > 0 ? rgb[c] / total : 0.0f;  // no view sees it: 0
  }
}

SPARSENVS_INLINE void ColourBlocks(const PackedColour& w, const ColourPointers& p, int64_t block_begin, int64_t block_end) {
  auto s = std::make_unique<ColourScratch>();
  for (int64_t b = block_begin; b < block_end; ++b) {
    const int64_t first = b * kBlockSamples;
    ColourBlock(w, p, first, std::min(kBlockSamples, p.samples - first), *s);
  }
}

// The density's weights laid out for Product.
struct PackedDensity {
  int64_t heads = 0, hidden = 0;
  std::vector<float> qkv_t, qkv_b, out_t, out_b, norm_w, norm_b;
  float eps = 1e-5f;
  std::vector<std::vector<float>> mlp_t, mlp_b;  // [in, hidden] each; the last one's [hidden] and [1]
};

// Per-thread work space for one ray of n samples (np: n rounded up to 16).
struct RayScratch {
  std::vector<float> qkv, attended, y, h1, h2, qt, scores, ot, top, total;
  std::vector<char> valid;  // [n]: the samples the ray's attention reads
  void Fit(int64_t n, int64_t np, int64_t hidden) {
    if (static_cast<int64_t>(valid.size()) < n) valid.resize(n);
    auto fit = [](std::vector<float>& v, int64_t size) {
      if (static_cast<int64_t>(v.size()) < size) v.resize(size);
    };
    fit(qkv, n * 3 * kDim), fit(attended, n * kDim), fit(y, n * kDim), fit(h1, n * hidden), fit(h2, n * hidden);
    fit(qt, kDim * np), fit(scores, n * np), fit(ot, kDim * np), fit(top, np), fit(total, np);
  }
};

// Attention of a ray's n tokens over its valid ones, every head, vectorised over the queries: for
// head h, S[j][i] = q_i . k_j / sqrt(dh) for 16 queries i at a time, its softmax over j, and the
// output's transpose O[c][i] = sum_j v_j[c] P[j][i].
SPARSENVS_INLINE void AttendAlongRay(const float* qkv, int64_t n, const bool* valid, int64_t heads, float* out, RayScratch& s) {
  const int64_t dh = kDim / heads, np = (n + 15) / 16 * 16, ld = 3 * kDim;
  const float scale = 1.0f / std::sqrt(static_cast<float>(dh));
  float *qt = s.qt.data(), *scores = s.scores.data(), *ot = s.ot.data(), *top = s.top.data(), *total = s.total.data();
  for (int64_t h = 0; h < heads; ++h) {
    const int64_t col = h * dh;
    for (int64_t c = 0; c < dh; ++c)
      for (int64_t i = 0; i < np; ++i) qt[c * np + i] = i < n ? qkv[i * ld + col + c] * scale : 0.0f;
    for (int64_t b = 0; b < np; b += 16) Store(top + b, Splat(-INFINITY));
    for (int64_t j = 0; j < n; ++j) {
      if (!valid[j]) continue;
      const float* k = qkv + j * ld + kDim + col;
      for (int64_t b = 0; b < np; b += 16) {
        V16 acc{};
        for (int64_t c = 0; c < dh; ++c) acc += k[c] * Load(qt + c * np + b);
        Store(scores + j * np + b, acc);
        const V16 t = Load(top + b);
        Store(top + b, acc > t ? acc : t);
      }
    }
    for (int64_t i = 0; i < dh * np; i += 16) Store(ot + i, V16{});
    for (int64_t b = 0; b < np; b += 16) Store(total + b, V16{});
    for (int64_t j = 0; j < n; ++j) {
      if (!valid[j]) continue;
      const float* v = qkv + j * ld + 2 * kDim + col;
      for (int64_t b = 0; b < np; b += 16) {
        const V16 e = Exp(Load(scores + j * np + b) - Load(top + b));
        Store(total + b, Load(total + b) + e);
        for (int64_t c = 0; c < dh; ++c) Store(ot + c * np + b, Load(ot + c * np + b) + v[c] * e);
      }
    }
    for (int64_t c = 0; c < dh; ++c)
      for (int64_t i = 0; i < n; ++i) out[i * kDim + col + c] = ot[c * np + i] / total[i];
  }
}

// eqs. (4-5) for one ray of n samples: tokens x [n, D] -> sigma [n].
SPARSENVS_INLINE void DensityRay(const PackedDensity& w, const float* x, const bool* seen, int64_t n, float* sigma, RayScratch& s) {
  if (n == 0) return;
  const int64_t np = (n + 15) / 16 * 16, hidden = w.hidden;
  s.Fit(n, np, hidden);
  bool any = false;
  for (int64_t j = 0; j < n; ++j) any = any || seen[j];
  bool* valid = reinterpret_cast<bool*>(s.valid.data());
  for (int64_t j = 0; j < n; ++j) valid[j] = !any || seen[j];  // a ray no view sees attends to all (zeroed below)
  Product<3 * kDim>(x, n, kDim, kDim, w.qkv_t.data(), 3 * kDim, w.qkv_b.data(), s.qkv.data(), 3 * kDim, false);
  AttendAlongRay(s.qkv.data(), n, valid, w.heads, s.attended.data(), s);
  std::memcpy(s.y.data(), x, n * kDim * sizeof(float));
  Product<kDim>(s.attended.data(), n, kDim, kDim, w.out_t.data(), kDim, w.out_b.data(), s.y.data(), kDim, true);
  Normalize(s.y.data(), n, kDim, w.norm_w.data(), w.norm_b.data(), w.eps, s.attended.data(), kDim);
  const int64_t layers = static_cast<int64_t>(w.mlp_t.size());
  HiddenLayer(s.attended.data(), n, kDim, w.mlp_t[0].data(), w.mlp_b[0].data(), hidden, s.h1.data());
  float *a = s.h1.data(), *b = s.h2.data();
  for (int64_t l = 1; l + 1 < layers; ++l) {
    HiddenLayer(a, n, hidden, w.mlp_t[l].data(), w.mlp_b[l].data(), hidden, b);
    std::swap(a, b);
  }
  const float* last = w.mlp_t[layers - 1].data();
  const float last_bias = w.mlp_b[layers - 1][0];
  for (int64_t i = 0; i < n; ++i) {
    const float o = Dot(a + i * hidden, last, hidden) + last_bias;
    // softplus as torch computes it (beta 1, linear above 20)
    sigma[i] = seen[i] ? (o > 20.0f ? o : std::log1p(std::exp(o))) : 0.0f;
  }
}

SPARSENVS_INLINE void DensityRays(const PackedDensity& w, const float* tokens, const bool* seen, int64_t n, float* sigma, int64_t begin,
                                  int64_t end) {
  RayScratch s;
  for (int64_t r = begin; r < end; ++r) DensityRay(w, tokens + r * n * kDim, seen + r * n, n, sigma + r * n, s);
}

// One copy of each kernel per instruction set: the helpers above are inlined into each.
SPARSENVS_AVX512 void DensityAvx512(const PackedDensity& w, const float* t, const bool* s, int64_t n, float* o, int64_t b, int64_t e) {
  DensityRays(w, t, s, n, o, b, e);
}
SPARSENVS_AVX2 void DensityAvx2(const PackedDensity& w, const float* t, const bool* s, int64_t n, float* o, int64_t b, int64_t e) {
  DensityRays(w, t, s, n, o, b, e);
}
void DensityBaseline(const PackedDensity& w, const float* t, const bool* s, int64_t n, float* o, int64_t b, int64_t e) {
  DensityRays(w, t, s, n, o, b, e);
}
SPARSENVS_AVX512 void ColourAvx512(const PackedColour& w, const ColourPointers& p, int64_t b, int64_t e) { ColourBlocks(w, p, b, e); }
SPARSENVS_AVX2 void ColourAvx2(const PackedColour& w, const ColourPointers& p, int64_t b, int64_t e) { ColourBlocks(w, p, b, e); }
void ColourBaseline(const PackedColour& w, const ColourPointers& p, int64_t b, int64_t e) { ColourBlocks(w, p, b, e); }

}  // namespace

bool FusedColourHiddenFits(int64_t hidden) { return hidden == 32 || hidden == 64; }

torch::Tensor FusedColourBlend(const ColourWeights& w, const FusionInputs& in, const torch::Tensor& colours_in, const torch::Tensor& points_in,
                               const torch::Tensor& directions_in, const torch::Tensor& centres_in, FusionIsa isa) {
  CheckIsa(isa);
  const int64_t m = in.ignore_views.size(0), v = in.ignore_views.size(1), d = in.f_rows.size(1);
  if (v < 1 || v > kMaxViews) throw std::invalid_argument("FusedColourBlend: 1 to 15 views");
  PackedColour p;
  p.d = d, p.views = v, p.hidden = w.in_view.size(0), p.colours = w.in_colour.defined();
  if (!FusedColourHiddenFits(p.hidden)) throw std::invalid_argument("FusedColourBlend: the hidden width must be 32 or 64");
  const int64_t h = p.hidden;
  CheckShape(w.in_view, {h, d}, "in_view");
  CheckShape(w.in_sample, {h, 2 * d}, "in_sample");
  CheckShape(w.in_bias, {h}, "in_bias");
  CheckShape(w.in_delta, {h, 4}, "in_delta");
  CheckShape(w.mid_weight, {h, h}, "mid_weight");
  CheckShape(w.out_weight, {1, h}, "out_weight");
  CheckShape(w.mid_bias, {h}, "mid_bias");
  CheckShape(w.out_bias, {1}, "out_bias");
  p.view_t = Transposed(w.in_view), p.sample_t = Transposed(w.in_sample), p.bias = Values(w.in_bias), p.delta_t = Transposed(w.in_delta);
  p.mid_t = Transposed(w.mid_weight), p.mid_b = Values(w.mid_bias), p.out_w = Values(w.out_weight), p.out_b = Values(w.out_bias)[0];
  if (p.colours) {
    CheckShape(w.in_colour, {h, 3}, "in_colour");
    CheckShape(w.in_colour_stats, {h, 6}, "in_colour_stats");
    p.colour_t = Transposed(w.in_colour), p.stats_t = Transposed(w.in_colour_stats);
  }
  auto floats = [](const torch::Tensor& t) { return t.to(torch::kFloat).contiguous(); };
  const torch::Tensor f = floats(in.f_rows), mean_var = floats(in.mean_var), ignore = in.ignore_views.to(torch::kBool).contiguous();
  const torch::Tensor colours = floats(colours_in), points = floats(points_in), directions = floats(directions_in), centres = floats(centres_in);
  CheckShape(f, {m * v, d}, "f_rows");
  CheckShape(mean_var, {m, 2 * d}, "mean_var");
  CheckShape(colours, {m, v, 3}, "colours");
  CheckShape(points, {m, 3}, "points");
  CheckShape(directions, {m, 3}, "directions");
  CheckShape(centres, {v, 3}, "centres");
  torch::Tensor colour_rows, stats;
  if (p.colours) {
    colour_rows = floats(in.colour_rows), stats = floats(in.colour_stats);
    CheckShape(colour_rows, {m * v, 3}, "colour_rows");
    CheckShape(stats, {m, 6}, "colour_stats");
  }
  torch::Tensor rgb = torch::empty({m, 3}, torch::kFloat);
  ColourPointers ptr;
  ptr.f = f.data_ptr<float>(), ptr.mean_var = mean_var.data_ptr<float>(), ptr.ignore = ignore.data_ptr<bool>();
  ptr.colours = colours.data_ptr<float>(), ptr.points = points.data_ptr<float>(), ptr.directions = directions.data_ptr<float>();
  ptr.centres = centres.data_ptr<float>(), ptr.rgb = rgb.data_ptr<float>(), ptr.samples = m;
  if (p.colours) ptr.colour_rows = colour_rows.data_ptr<float>(), ptr.stats = stats.data_ptr<float>();
  auto run = isa == FusionIsa::kAvx512 ? ColourAvx512 : isa == FusionIsa::kAvx2 ? ColourAvx2 : ColourBaseline;
  const int64_t blocks = (m + kBlockSamples - 1) / kBlockSamples;
  at::parallel_for(0, blocks, 16, [&](int64_t begin, int64_t end) { run(p, ptr, begin, end); });
  return rgb;
}

bool FusedDensityHiddenFits(int64_t hidden) { return hidden == 32 || hidden == 64; }

torch::Tensor FusedDensity(const DensityWeights& w, const torch::Tensor& tokens_in, const torch::Tensor& seen_in, FusionIsa isa) {
  CheckIsa(isa);
  if (tokens_in.dim() != 3 || tokens_in.size(2) != kDim) throw std::invalid_argument("FusedDensity: tokens must be [R,N,32]");
  const int64_t r = tokens_in.size(0), n = tokens_in.size(1);
  CheckShape(seen_in, {r, n}, "seen");
  if (w.heads <= 0 || kDim % w.heads) throw std::invalid_argument("FusedDensity: heads must divide the token width");
  if (w.mlp_weights.size() < 2 || w.mlp_weights.size() != w.mlp_biases.size())
    throw std::invalid_argument("FusedDensity: the MLP needs at least two layers, each with a bias");
  PackedDensity p;
  p.heads = w.heads;
  p.hidden = w.mlp_weights[0].size(0);
  if (!FusedDensityHiddenFits(p.hidden)) throw std::invalid_argument("FusedDensity: the MLP's hidden width must be 32 or 64");
  CheckShape(w.qkv_weight, {3 * kDim, kDim}, "qkv_weight");
  CheckShape(w.out_weight, {kDim, kDim}, "out_weight");
  CheckShape(w.qkv_bias, {3 * kDim}, "qkv_bias");
  for (const torch::Tensor* t : {&w.out_bias, &w.norm_weight, &w.norm_bias}) CheckShape(*t, {kDim}, "a norm or bias");
  p.qkv_t = Transposed(w.qkv_weight), p.qkv_b = Values(w.qkv_bias), p.out_t = Transposed(w.out_weight), p.out_b = Values(w.out_bias);
  p.norm_w = Values(w.norm_weight), p.norm_b = Values(w.norm_bias), p.eps = static_cast<float>(w.norm_eps);
  const size_t layers = w.mlp_weights.size();
  for (size_t l = 0; l < layers; ++l) {
    const int64_t in = l == 0 ? kDim : p.hidden, out = l + 1 == layers ? 1 : p.hidden;
    CheckShape(w.mlp_weights[l], {out, in}, "mlp weight");
    CheckShape(w.mlp_biases[l], {out}, "mlp bias");
    p.mlp_t.push_back(l + 1 == layers ? Values(w.mlp_weights[l]) : Transposed(w.mlp_weights[l]));
    p.mlp_b.push_back(Values(w.mlp_biases[l]));
  }
  const torch::Tensor tokens = tokens_in.to(torch::kFloat).contiguous(), seen = seen_in.to(torch::kBool).contiguous();
  torch::Tensor sigma = torch::empty({r, n}, torch::kFloat);
  auto run = isa == FusionIsa::kAvx512 ? DensityAvx512 : isa == FusionIsa::kAvx2 ? DensityAvx2 : DensityBaseline;
  const float* t = tokens.data_ptr<float>();
  const bool* sp = seen.data_ptr<bool>();
  float* o = sigma.data_ptr<float>();
  at::parallel_for(0, r, std::max<int64_t>(1, 4096 / std::max<int64_t>(n, 1)), [&](int64_t begin, int64_t end) { run(p, t, sp, n, o, begin, end); });
  return sigma;
}


}  // namespace sparsenvs
