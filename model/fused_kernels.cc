#include "model/fused_kernels.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <stdexcept>

// The kernel's 16-float vectors are passed between always-inlined helpers only; GCC's note that
// such a vector would be passed differently across a real call with and without AVX-512 does not apply.
#pragma GCC diagnostic ignored "-Wpsabi"

namespace sparsenvs {
namespace {

constexpr int64_t kDim = kFusedFusionDim;
constexpr int64_t kFfn = 2 * kDim;        // TransformerLayer's feed-forward width in the network
constexpr int64_t kBlockSamples = 16;     // samples taken through the layers together
constexpr int64_t kMaxViews = kFusedMaxViews;  // tokens per sample: class token + views
constexpr int64_t kMaxTokens = kMaxViews + 1;

// 16 floats; loads and stores of it need no alignment.
typedef float V16 __attribute__((vector_size(64), aligned(4), may_alias));
typedef int I16 __attribute__((vector_size(64), aligned(4), may_alias));

#define SPARSENVS_INLINE [[gnu::always_inline]] inline

SPARSENVS_INLINE V16 Load(const float* p) { return *reinterpret_cast<const V16*>(p); }
SPARSENVS_INLINE void Store(float* p, V16 v) { *reinterpret_cast<V16*>(p) = v; }
SPARSENVS_INLINE V16 Splat(float x) { return V16{} + x; }

SPARSENVS_INLINE float Sum(V16 v) {
  float s = 0;
  for (int i = 0; i < 16; ++i) s += v[i];
  return s;
}

// e^x: the exponent's integer part scales a degree-6 polynomial of the remainder (Cephes' expf),
// relative error ~1e-7; x below -87 gives ~1e-38, not 0.
SPARSENVS_INLINE V16 Exp(V16 x) {
  x = x < -87.0f ? Splat(-87.0f) : x;
  x = x > 88.0f ? Splat(88.0f) : x;
  const V16 fx = x * 1.44269504088896341f + 0.5f;
  I16 n = __builtin_convertvector(fx, I16);  // truncates towards 0: make it the floor
  V16 nf = __builtin_convertvector(n, V16);
  const I16 above = nf > fx;                 // -1 where true
  n = n + above;
  nf = __builtin_convertvector(n, V16);
  x = x - nf * 0.693359375f - nf * -2.12194440e-4f;
  V16 y = Splat(1.9875691500e-4f);
  y = y * x + 1.3981999507e-3f;
  y = y * x + 8.3334519073e-3f;
  y = y * x + 4.1665795894e-2f;
  y = y * x + 1.6666665459e-1f;
  y = y * x + 5.0000001201e-1f;
  y = y * (x * x) + x + 1.0f;
  const I16 scale = (n + 127) << 23;
  return y * reinterpret_cast<const V16&>(scale);
}

// 0.5 x (1 + erf(x / sqrt 2)). erf from Abramowitz and Stegun 7.1.26 (|error| <= 1.5e-7):
// 1 - erf(u) = p(t) e^{-u^2} with t = 1 / (1 + 0.3275911 u) for u >= 0; for u < 0, 1 + erf(u) is
// that same small value, formed without cancellation.
SPARSENVS_INLINE V16 Gelu(V16 x) {
  const V16 u = x * 0.70710678118654752f;
  const V16 a = u < 0.0f ? -u : u;
  const V16 t = 1.0f / (1.0f + 0.3275911f * a);
  V16 p = Splat(1.061405429f);
  p = p * t - 1.453152027f;
  p = p * t + 1.421413741f;
  p = p * t - 0.284496736f;
  p = p * t + 0.254829592f;
  const V16 tail = p * t * Exp(-(a * a));  // 1 - erf(|u|)
  const V16 one_plus_erf = u < 0.0f ? tail : 2.0f - tail;
  return 0.5f * x * one_plus_erf;
}

// y[r, 0:OUT] (=, or += with add) x[r, 0:in] . wt[0:in, 0:OUT] (+ bias) for `rows` rows; x's rows are
// ldx apart, wt's ldw, y's ldy. Four rows at a time keep 4 x OUT/16 accumulators in registers.
template <int64_t OUT>
SPARSENVS_INLINE void Product(const float* x, int64_t rows, int64_t in, int64_t ldx, const float* wt, int64_t ldw, const float* bias, float* y,
                              int64_t ldy, bool add) {
  static_assert(OUT % 16 == 0);
  constexpr int64_t kVectors = OUT / 16;
  int64_t r = 0;
  for (; r + 4 <= rows; r += 4) {
    V16 acc[4][kVectors];
    for (int64_t k = 0; k < 4; ++k)
      for (int64_t j = 0; j < kVectors; ++j) acc[k][j] = bias ? Load(bias + 16 * j) : V16{};
    for (int64_t i = 0; i < in; ++i) {
      V16 w[kVectors];
      for (int64_t j = 0; j < kVectors; ++j) w[j] = Load(wt + i * ldw + 16 * j);
      for (int64_t k = 0; k < 4; ++k) {
        const float s = x[(r + k) * ldx + i];
        for (int64_t j = 0; j < kVectors; ++j) acc[k][j] += s * w[j];
      }
    }
    for (int64_t k = 0; k < 4; ++k)
      for (int64_t j = 0; j < kVectors; ++j) {
        float* out = y + (r + k) * ldy + 16 * j;
        Store(out, add ? Load(out) + acc[k][j] : acc[k][j]);
      }
  }
  for (; r < rows; ++r) {
    V16 acc[kVectors];
    for (int64_t j = 0; j < kVectors; ++j) acc[j] = bias ? Load(bias + 16 * j) : V16{};
    for (int64_t i = 0; i < in; ++i) {
      const float s = x[r * ldx + i];
      for (int64_t j = 0; j < kVectors; ++j) acc[j] += s * Load(wt + i * ldw + 16 * j);
    }
    for (int64_t j = 0; j < kVectors; ++j) {
      float* out = y + r * ldy + 16 * j;
      Store(out, add ? Load(out) + acc[j] : acc[j]);
    }
  }
}

// LayerNorm over the D = 32 values of each of `rows` rows (x's ldx apart) into y (ldy apart).
SPARSENVS_INLINE void Normalize(const float* x, int64_t rows, int64_t ldx, const float* gain, const float* bias, float eps, float* y,
                                int64_t ldy) {
  const V16 g0 = Load(gain), g1 = Load(gain + 16), b0 = Load(bias), b1 = Load(bias + 16);
  for (int64_t r = 0; r < rows; ++r) {
    const V16 a = Load(x + r * ldx), b = Load(x + r * ldx + 16);
    const float mean = Sum(a + b) / kDim;
    const V16 da = a - mean, db = b - mean;
    const float var = Sum(da * da + db * db) / kDim;
    const float inv = 1.0f / std::sqrt(var + eps);
    Store(y + r * ldy, da * inv * g0 + b0);
    Store(y + r * ldy + 16, db * inv * g1 + b1);
  }
}

// The weights laid out for Product: every matrix [in, out], float.
struct PackedLayer {
  std::vector<float> norm1_w, norm1_b, qkv_t, qkv_b, out_t, out_b, norm2_w, norm2_b, ffn1_t, ffn1_b, ffn2_t, ffn2_b;
  float eps1 = 1e-5f, eps2 = 1e-5f;
};

struct Packed {
  int64_t d = 0, views = 0, heads = 0;
  bool colours = false;
  std::vector<float> in_view_t, in_sample_t, in_bias, in_colour_t, in_stats_t, class_token;
  std::vector<PackedLayer> layers;
};

std::vector<float> Values(const torch::Tensor& t) {
  const torch::Tensor c = t.detach().to(torch::kFloat).contiguous();
  return std::vector<float>(c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
}
std::vector<float> Transposed(const torch::Tensor& w) { return Values(w.detach().t()); }

void CheckShape(const torch::Tensor& t, std::initializer_list<int64_t> shape, const char* name) {
  if (!t.defined() || t.sizes() != c10::IntArrayRef(shape))
    throw std::invalid_argument(std::string("fused kernels: ") + name + " has the wrong shape");
}

Packed Pack(const FusionWeights& w, int64_t d, int64_t views) {
  Packed p;
  p.d = d, p.views = views, p.heads = w.heads;
  p.colours = w.in_colour.defined();
  CheckShape(w.in_view, {kDim, d}, "in_view");
  CheckShape(w.in_sample, {kDim, 2 * d}, "in_sample");
  CheckShape(w.in_bias, {kDim}, "in_bias");
  CheckShape(w.class_token.reshape({-1}), {kDim}, "class_token");
  p.in_view_t = Transposed(w.in_view), p.in_sample_t = Transposed(w.in_sample), p.in_bias = Values(w.in_bias);
  p.class_token = Values(w.class_token);
  if (p.colours) {
    CheckShape(w.in_colour, {kDim, 3}, "in_colour");
    CheckShape(w.in_colour_stats, {kDim, 6}, "in_colour_stats");
    p.in_colour_t = Transposed(w.in_colour), p.in_stats_t = Transposed(w.in_colour_stats);
  }
  for (const FusionLayerWeights& l : w.layers) {
    CheckShape(l.qkv_weight, {3 * kDim, kDim}, "qkv_weight");
    CheckShape(l.out_weight, {kDim, kDim}, "out_weight");
    CheckShape(l.ffn1_weight, {kFfn, kDim}, "ffn1_weight");
    CheckShape(l.ffn2_weight, {kDim, kFfn}, "ffn2_weight");
    for (const torch::Tensor* t : {&l.norm1_weight, &l.norm1_bias, &l.norm2_weight, &l.norm2_bias, &l.out_bias, &l.ffn2_bias}) CheckShape(*t, {kDim}, "a norm or bias");
    CheckShape(l.qkv_bias, {3 * kDim}, "qkv_bias");
    CheckShape(l.ffn1_bias, {kFfn}, "ffn1_bias");
    PackedLayer q;
    q.norm1_w = Values(l.norm1_weight), q.norm1_b = Values(l.norm1_bias), q.norm2_w = Values(l.norm2_weight), q.norm2_b = Values(l.norm2_bias);
    q.qkv_t = Transposed(l.qkv_weight), q.qkv_b = Values(l.qkv_bias), q.out_t = Transposed(l.out_weight), q.out_b = Values(l.out_bias);
    q.ffn1_t = Transposed(l.ffn1_weight), q.ffn1_b = Values(l.ffn1_bias), q.ffn2_t = Transposed(l.ffn2_weight), q.ffn2_b = Values(l.ffn2_bias);
    q.eps1 = static_cast<float>(l.norm1_eps), q.eps2 = static_cast<float>(l.norm2_eps);
    p.layers.push_back(std::move(q));
  }
  return p;
}

struct Pointers {
  const float* f = nullptr;       // [M*V,d]
  const float* mean_var = nullptr;
  const float* colour = nullptr;  // [M*V,3]
  const float* stats = nullptr;   // [M,6]
  const bool* ignore = nullptr;   // [M,V]
  float* out = nullptr;           // [M,D]
  int64_t samples = 0;
};

// The view fusion keeps its 16 samples one per vector lane: element (token t, channel c) of the
// block is the vector at (t * channels + c) * 16. Every step is then a vector operation across the
// samples: the products broadcast a weight against 16 samples' inputs, and the layer norms and the
// 4-token attention need no sums across lanes.
constexpr int64_t kLanes = 16;
static_assert(kLanes == kBlockSamples);

// y[t][o] (= or +=) b[o] + sum_i wt[i][o] x[t][i] for `tokens` tokens of `in` channels; out a multiple of 16.
SPARSENVS_INLINE void LaneProduct(const float* x, int64_t tokens, int64_t in, const float* wt, int64_t ldw, const float* bias, int64_t out, float* y,
                                  bool add) {
  for (int64_t t = 0; t < tokens; ++t) {
    const float* xt = x + t * in * kLanes;
    float* yt = y + t * out * kLanes;
    for (int64_t o = 0; o < out; o += 16) {
      V16 acc[16];
      for (int64_t k = 0; k < 16; ++k) acc[k] = bias ? Splat(bias[o + k]) : V16{};
      for (int64_t i = 0; i < in; ++i) {
        const V16 xv = Load(xt + i * kLanes);
        const float* w = wt + i * ldw + o;
        for (int64_t k = 0; k < 16; ++k) acc[k] += w[k] * xv;
      }
      for (int64_t k = 0; k < 16; ++k) {
        float* dst = yt + (o + k) * kLanes;
        Store(dst, add ? Load(dst) + acc[k] : acc[k]);
      }
    }
  }
}

// 1 / sqrt(x) for x > 0: the classic bit-level estimate refined by three Newton steps (float precision).
SPARSENVS_INLINE V16 InverseSqrt(V16 x) {
  const I16 bits = 0x5f3759df - (reinterpret_cast<const I16&>(x) >> 1);
  V16 y = reinterpret_cast<const V16&>(bits);
  for (int i = 0; i < 3; ++i) y = y * (1.5f - 0.5f * x * y * y);
  return y;
}

// LayerNorm over the D channels of each of `tokens` tokens.
SPARSENVS_INLINE void LaneNormalize(const float* x, int64_t tokens, const float* gain, const float* bias, float eps, float* y) {
  for (int64_t t = 0; t < tokens; ++t) {
    const float* xt = x + t * kDim * kLanes;
    float* yt = y + t * kDim * kLanes;
    V16 sum{};
    for (int64_t c = 0; c < kDim; ++c) sum += Load(xt + c * kLanes);
    const V16 mean = sum * (1.0f / kDim);
    V16 var{};
    for (int64_t c = 0; c < kDim; ++c) {
      const V16 d = Load(xt + c * kLanes) - mean;
      var += d * d;
    }
    const V16 inv = InverseSqrt(var * (1.0f / kDim) + eps);
    for (int64_t c = 0; c < kDim; ++c) Store(yt + c * kLanes, (Load(xt + c * kLanes) - mean) * inv * gain[c] + bias[c]);
  }
}

// Attention of `queries` query tokens (q, token stride qs) over t tokens whose keys and values
// are at k and v (token stride kvs), every head; valid[j]: 1 in the lanes where token j is attended to.
SPARSENVS_INLINE void LaneAttend(const float* q, int64_t qs, int64_t queries, const float* k, const float* v, int64_t kvs, int64_t t,
                                 const V16* valid, int64_t heads, float* out) {
  const int64_t dh = kDim / heads;
  const float scale = 1.0f / std::sqrt(static_cast<float>(dh));
  V16 score[kMaxTokens];
  for (int64_t i = 0; i < queries; ++i)
    for (int64_t h = 0; h < heads; ++h) {
      const float* qi = q + i * qs + h * dh * kLanes;
      V16 top = Splat(-INFINITY);
      for (int64_t j = 0; j < t; ++j) {
        const float* kj = k + j * kvs + h * dh * kLanes;
        V16 acc{};
        for (int64_t c = 0; c < dh; ++c) acc += Load(qi + c * kLanes) * Load(kj + c * kLanes);
        score[j] = acc * scale;
        top = valid[j] > 0.0f && score[j] > top ? score[j] : top;
      }
      V16 total{};
      for (int64_t j = 0; j < t; ++j) {
        score[j] = Exp((valid[j] > 0.0f ? score[j] : top) - top) * valid[j];
        total += score[j];
      }
      const V16 inv = 1.0f / total;
      for (int64_t c = 0; c < dh; ++c) {
        V16 acc{};
        for (int64_t j = 0; j < t; ++j) acc += score[j] * Load(v + j * kvs + (h * dh + c) * kLanes);
        Store(out + (i * kDim + h * dh + c) * kLanes, acc * inv);
      }
    }
}

// Per-thread work space for one block of 16 samples.
struct Scratch {
  float x[kMaxTokens * kDim * kLanes];        // the tokens
  float y[kMaxTokens * kDim * kLanes];        // normalised tokens
  float attended[kMaxTokens * kDim * kLanes];
  float qkv[kMaxTokens * 3 * kDim * kLanes];  // queries, keys, values (the last layer: keys and values)
  float hidden[kMaxTokens * kFfn * kLanes];   // the feed-forward layer's inner activations
  float query[kDim * kLanes], first[kDim * kLanes], per_sample[kDim * kLanes];
  float stats[6 * kLanes], colours[kMaxViews * 3 * kLanes];
  std::vector<float> features, mean_var;      // [views][d][16], [2d][16]
  V16 valid[kMaxTokens];
};

// x += FFN(LN2(x)) on `tokens` tokens.
SPARSENVS_INLINE void LaneFeedForward(const PackedLayer& l, float* x, int64_t tokens, Scratch& s) {
  LaneNormalize(x, tokens, l.norm2_w.data(), l.norm2_b.data(), l.eps2, s.y);
  LaneProduct(s.y, tokens, kDim, l.ffn1_t.data(), kFfn, l.ffn1_b.data(), kFfn, s.hidden, false);
  for (int64_t i = 0; i < tokens * kFfn * kLanes; i += 16) Store(s.hidden + i, Gelu(Load(s.hidden + i)));
  LaneProduct(s.hidden, tokens, kFfn, l.ffn2_t.data(), kDim, l.ffn2_b.data(), kDim, x, true);
}

// Samples [first, first + count) (count <= 16; the other lanes are zeros seen by no view): every
// layer, the class token written to p.out.
SPARSENVS_INLINE void FuseBlock(const Packed& w, const Pointers& p, int64_t first, int64_t count, Scratch& s) {
  const int64_t v = w.views, t = v + 1, d = w.d;
  // The inputs, one sample per lane.
  float* f = s.features.data();
  std::memset(f, 0, v * d * kLanes * sizeof(float));
  float* mean_var = s.mean_var.data();
  std::memset(mean_var, 0, 2 * d * kLanes * sizeof(float));
  for (int64_t lane = 0; lane < count; ++lane) {
    const float* fs = p.f + (first + lane) * v * d;
    for (int64_t i = 0; i < v * d; ++i) f[i * kLanes + lane] = fs[i];
    const float* ms = p.mean_var + (first + lane) * 2 * d;
    for (int64_t i = 0; i < 2 * d; ++i) mean_var[i * kLanes + lane] = ms[i];
  }
  s.valid[0] = Splat(1.0f);  // the class token
  for (int64_t j = 0; j < v; ++j) {
    s.valid[j + 1] = V16{};
    for (int64_t lane = 0; lane < count; ++lane) s.valid[j + 1][lane] = p.ignore[(first + lane) * v + j] ? 0.0f : 1.0f;
  }
  // eq. (3): each view's token W_f f + (W_mv [mean || var] + b) (+ the colour terms); the class token first.
  LaneProduct(mean_var, 1, 2 * d, w.in_sample_t.data(), kDim, w.in_bias.data(), kDim, s.per_sample, false);
  float* x = s.x;
  LaneProduct(f, v, d, w.in_view_t.data(), kDim, nullptr, kDim, x + kDim * kLanes, false);
  if (w.colours) {
    std::memset(s.stats, 0, sizeof(s.stats));
    std::memset(s.colours, 0, v * 3 * kLanes * sizeof(float));
    for (int64_t lane = 0; lane < count; ++lane) {
      for (int64_t i = 0; i < 6; ++i) s.stats[i * kLanes + lane] = p.stats[(first + lane) * 6 + i];
      for (int64_t i = 0; i < v * 3; ++i) s.colours[i * kLanes + lane] = p.colour[(first + lane) * v * 3 + i];
    }
    LaneProduct(s.stats, 1, 6, w.in_stats_t.data(), kDim, nullptr, kDim, s.per_sample, true);
    LaneProduct(s.colours, v, 3, w.in_colour_t.data(), kDim, nullptr, kDim, x + kDim * kLanes, true);
  }
  for (int64_t c = 0; c < kDim; ++c) Store(x + c * kLanes, Splat(w.class_token[c]));
  for (int64_t j = 1; j < t; ++j)
    for (int64_t c = 0; c < kDim; ++c) {
      float* xc = x + (j * kDim + c) * kLanes;
      Store(xc, Load(xc) + Load(s.per_sample + c * kLanes));
    }
  const int64_t layers = static_cast<int64_t>(w.layers.size()), token = kDim * kLanes, qkv_token = 3 * kDim * kLanes;
  for (int64_t li = 0; li + 1 < layers; ++li) {
    const PackedLayer& l = w.layers[li];
    LaneNormalize(x, t, l.norm1_w.data(), l.norm1_b.data(), l.eps1, s.y);
    LaneProduct(s.y, t, kDim, l.qkv_t.data(), 3 * kDim, l.qkv_b.data(), 3 * kDim, s.qkv, false);
    LaneAttend(s.qkv, qkv_token, t, s.qkv + token, s.qkv + 2 * token, qkv_token, t, s.valid, w.heads, s.attended);
    LaneProduct(s.attended, t, kDim, l.out_t.data(), kDim, l.out_b.data(), kDim, x, true);
    LaneFeedForward(l, x, t, s);
  }
  // The last layer: keys and values of every token ([t][64]), the class token's row alone through the rest.
  const PackedLayer& l = w.layers[layers - 1];
  LaneNormalize(x, t, l.norm1_w.data(), l.norm1_b.data(), l.eps1, s.y);
  LaneProduct(s.y, t, kDim, l.qkv_t.data() + kDim, 3 * kDim, l.qkv_b.data() + kDim, 2 * kDim, s.qkv, false);
  LaneProduct(s.y, 1, kDim, l.qkv_t.data(), 3 * kDim, l.qkv_b.data(), kDim, s.query, false);
  LaneAttend(s.query, token, 1, s.qkv, s.qkv + token, 2 * token, t, s.valid, w.heads, s.attended);
  std::memcpy(s.first, x, token * sizeof(float));
  LaneProduct(s.attended, 1, kDim, l.out_t.data(), kDim, l.out_b.data(), kDim, s.first, true);
  LaneFeedForward(l, s.first, 1, s);
  for (int64_t lane = 0; lane < count; ++lane) {
    float* out = p.out + (first + lane) * kDim;
    bool seen = false;
    for (int64_t j = 1; j < t; ++j) seen = seen || s.valid[j][lane] > 0.0f;
    for (int64_t c = 0; c < kDim; ++c) out[c] = seen ? s.first[c * kLanes + lane] : 0.0f;
  }
}

SPARSENVS_INLINE void FuseBlocks(const Packed& w, const Pointers& p, int64_t block_begin, int64_t block_end) {
  auto s = std::make_unique<Scratch>();
  s->features.resize(w.views * w.d * kLanes);
  s->mean_var.resize(2 * w.d * kLanes);
  for (int64_t b = block_begin; b < block_end; ++b) {
    const int64_t first = b * kBlockSamples;
    FuseBlock(w, p, first, std::min(kBlockSamples, p.samples - first), *s);
  }
}

SPARSENVS_INLINE void GeluValues(float* x, int64_t n) {
  int64_t i = 0;
  for (; i + 16 <= n; i += 16) Store(x + i, Gelu(Load(x + i)));
  if (i < n) {
    float tail[16] = {};
    std::memcpy(tail, x + i, (n - i) * sizeof(float));
    Store(tail, Gelu(Load(tail)));
    std::memcpy(x + i, tail, (n - i) * sizeof(float));
  }
}

// y (= or +=) x . wt + b for an output width of 32 or 64 (the hidden widths the kernels take).
SPARSENVS_INLINE void ProductOfWidth(int64_t width, const float* x, int64_t rows, int64_t in, int64_t ldx, const float* wt, const float* bias,
                                     float* y, bool add) {
  if (width == 64) Product<64>(x, rows, in, ldx, wt, 64, bias, y, 64, add);
  else Product<32>(x, rows, in, ldx, wt, 32, bias, y, 32, add);
}

SPARSENVS_INLINE void Relu(float* y, int64_t n) {
  for (int64_t i = 0; i < n; i += 16) {
    const V16 v = Load(y + i);
    Store(y + i, v < 0.0f ? V16{} : v);
  }
}

// x . w over n values, n a multiple of 16: an MLP's one-output last layer.
SPARSENVS_INLINE float Dot(const float* x, const float* w, int64_t n) {
  V16 acc{};
  for (int64_t c = 0; c < n; c += 16) acc += Load(x + c) * Load(w + c);
  return Sum(acc);
}

// y[r, 0:hidden] = relu(x[r] . wt + b), for the widths the kernels take (32 or 64).
SPARSENVS_INLINE void HiddenLayer(const float* x, int64_t rows, int64_t in, const float* wt, const float* bias, int64_t hidden, float* y) {
  ProductOfWidth(hidden, x, rows, in, in, wt, bias, y, false);
  Relu(y, rows * hidden);
}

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

// One copy of the kernel per instruction set: the helpers above are inlined into each.
#define SPARSENVS_AVX512 __attribute__((target("avx512f,avx512dq,avx512vl,avx512bw,avx2,fma,bmi2")))
#define SPARSENVS_AVX2 __attribute__((target("avx2,fma,bmi2")))
SPARSENVS_AVX512 void FuseBlocksAvx512(const Packed& w, const Pointers& p, int64_t b, int64_t e) { FuseBlocks(w, p, b, e); }
SPARSENVS_AVX2 void FuseBlocksAvx2(const Packed& w, const Pointers& p, int64_t b, int64_t e) { FuseBlocks(w, p, b, e); }
void FuseBlocksBaseline(const Packed& w, const Pointers& p, int64_t b, int64_t e) { FuseBlocks(w, p, b, e); }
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
SPARSENVS_AVX512 void GeluAvx512(float* x, int64_t n) { GeluValues(x, n); }
SPARSENVS_AVX2 void GeluAvx2(float* x, int64_t n) { GeluValues(x, n); }
void GeluBaseline(float* x, int64_t n) { GeluValues(x, n); }

void CheckIsa(FusionIsa isa) {
  if (!CpuRunsIsa(isa)) throw std::invalid_argument("fused kernels: this CPU does not run the instruction set asked for");
}

thread_local bool fused_kernels_enabled = false;

}  // namespace

bool CpuRunsIsa(FusionIsa isa) {
#if defined(__x86_64__) && defined(__GNUC__)
  switch (isa) {
    case FusionIsa::kBaseline: return true;
    case FusionIsa::kAvx2: return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi2");
    case FusionIsa::kAvx512:
      return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl") &&
             __builtin_cpu_supports("avx512bw") && CpuRunsIsa(FusionIsa::kAvx2);
  }
#endif
  return isa == FusionIsa::kBaseline;
}

FusionIsa BestFusionIsa() {
  static const FusionIsa best = CpuRunsIsa(FusionIsa::kAvx512) ? FusionIsa::kAvx512 : CpuRunsIsa(FusionIsa::kAvx2) ? FusionIsa::kAvx2 : FusionIsa::kBaseline;
  return best;
}

torch::Tensor FusedViewFusion(const FusionWeights& weights, const FusionInputs& in, FusionIsa isa) {
  CheckIsa(isa);
  if (weights.layers.empty()) throw std::invalid_argument("FusedViewFusion: no layers");
  if (weights.heads <= 0 || kDim % weights.heads)
    throw std::invalid_argument("FusedViewFusion: heads must divide the token width");
  const int64_t m = in.ignore_views.size(0), v = in.ignore_views.size(1);
  if (v < 1 || v > kMaxViews) throw std::invalid_argument("FusedViewFusion: 1 to 15 views");
  const int64_t d = in.f_rows.size(1);
  const Packed packed = Pack(weights, d, v);
  const torch::Tensor f = in.f_rows.to(torch::kFloat).contiguous(), mean_var = in.mean_var.to(torch::kFloat).contiguous();
  const torch::Tensor ignore = in.ignore_views.to(torch::kBool).contiguous();
  CheckShape(f, {m * v, d}, "f_rows");
  CheckShape(mean_var, {m, 2 * d}, "mean_var");
  torch::Tensor colour, stats;
  if (packed.colours) {
    colour = in.colour_rows.to(torch::kFloat).contiguous(), stats = in.colour_stats.to(torch::kFloat).contiguous();
    CheckShape(colour, {m * v, 3}, "colour_rows");
    CheckShape(stats, {m, 6}, "colour_stats");
  }
  torch::Tensor out = torch::empty({m, kDim}, torch::kFloat);
  Pointers p;
  p.f = f.data_ptr<float>(), p.mean_var = mean_var.data_ptr<float>(), p.ignore = ignore.data_ptr<bool>(), p.out = out.data_ptr<float>();
  if (packed.colours) p.colour = colour.data_ptr<float>(), p.stats = stats.data_ptr<float>();
  p.samples = m;
  auto run = isa == FusionIsa::kAvx512 ? FuseBlocksAvx512 : isa == FusionIsa::kAvx2 ? FuseBlocksAvx2 : FuseBlocksBaseline;
  const int64_t blocks = (m + kBlockSamples - 1) / kBlockSamples;
  at::parallel_for(0, blocks, 16, [&](int64_t begin, int64_t end) { run(packed, p, begin, end); });
  return out;
}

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

void KernelGelu(float* x, int64_t n, FusionIsa isa) {
  CheckIsa(isa);
  (isa == FusionIsa::kAvx512 ? GeluAvx512 : isa == FusionIsa::kAvx2 ? GeluAvx2 : GeluBaseline)(x, n);
}

FusedKernelScope::FusedKernelScope(bool on) : was_(fused_kernels_enabled) { fused_kernels_enabled = on; }
FusedKernelScope::~FusedKernelScope() { fused_kernels_enabled = was_; }
bool FusedKernelsEnabled() { return fused_kernels_enabled; }

}  // namespace sparsenvs
