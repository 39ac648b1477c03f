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

// One copy of the kernel per instruction set: the helpers above are inlined into each.
SPARSENVS_AVX512 void FuseBlocksAvx512(const Packed& w, const Pointers& p, int64_t b, int64_t e) { FuseBlocks(w, p, b, e); }
SPARSENVS_AVX2 void FuseBlocksAvx2(const Packed& w, const Pointers& p, int64_t b, int64_t e) { FuseBlocks(w, p, b, e); }
void FuseBlocksBaseline(const Packed& w, const Pointers& p, int64_t b, int64_t e) { FuseBlocks(w, p, b, e); }
SPARSENVS_AVX512 void GeluAvx512(float* x, int64_t n) { GeluValues(x, n); }
SPARSENVS_AVX2 void GeluAvx2(float* x, int64_t n) { GeluValues(x, n); }
void GeluBaseline(float* x, int64_t n) { GeluValues(x, n); }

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

std::vector<FusionIsa> IsasThisCpuRuns() {
  std::vector<FusionIsa> isas;
  for (FusionIsa isa : {FusionIsa::kBaseline, FusionIsa::kAvx2, FusionIsa::kAvx512})
    if (CpuRunsIsa(isa)) isas.push_back(isa);
  return isas;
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

void KernelGelu(float* x, int64_t n, FusionIsa isa) {
  CheckIsa(isa);
  (isa == FusionIsa::kAvx512 ? GeluAvx512 : isa == FusionIsa::kAvx2 ? GeluAvx2 : GeluBaseline)(x, n);
}

FusedKernelScope::FusedKernelScope(bool on) : was_(fused_kernels_enabled) { fused_kernels_enabled = on; }
FusedKernelScope::~FusedKernelScope() { fused_kernels_enabled = was_; }
bool FusedKernelsEnabled() { return fused_kernels_enabled; }

}  // namespace sparsenvs
