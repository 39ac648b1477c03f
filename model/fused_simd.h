#pragma once
// Internal to the fused kernels (model/fused_kernels.cc: view fusion; model/fused_heads.cc: the
// colour and density heads): 16-float vectors, the products and norms built from them, and the
// packing of weights; always inlined into each instruction set's copy of a kernel.
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <initializer_list>
#include <stdexcept>
#include <string>
#include <vector>

#include "model/fused_kernels.h"

// The kernel's 16-float vectors are passed between always-inlined helpers only; GCC's note that
// such a vector would be passed differently across a real call with and without AVX-512 does not apply.
#pragma GCC diagnostic ignored "-Wpsabi"

namespace sparsenvs::fused {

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


inline std::vector<float> Values(const torch::Tensor& t) {
  const torch::Tensor c = t.detach().to(torch::kFloat).contiguous();
  return std::vector<float>(c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
}
inline std::vector<float> Transposed(const torch::Tensor& w) { return Values(w.detach().t()); }

inline void CheckShape(const torch::Tensor& t, std::initializer_list<int64_t> shape, const char* name) {
  if (!t.defined() || t.sizes() != c10::IntArrayRef(shape))
    throw std::invalid_argument(std::string("fused kernels: ") + name + " has the wrong shape");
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

// One copy of the kernel per instruction set: the helpers above are inlined into each.
#define SPARSENVS_AVX512 __attribute__((target("avx512f,avx512dq,avx512vl,avx512bw,avx2,fma,bmi2")))
#define SPARSENVS_AVX2 __attribute__((target("avx2,fma,bmi2")))

inline void CheckIsa(FusionIsa isa) {
  if (!CpuRunsIsa(isa)) throw std::invalid_argument("fused kernels: this CPU does not run the instruction set asked for");
}

}  // namespace sparsenvs::fused
