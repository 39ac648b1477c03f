#include "model/small_attention.h"

#include <ATen/Parallel.h>

#include <cmath>
#include <limits>
#include <vector>

namespace sparsenvs {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

template <typename T>
void Forward(const T* q, const T* k, const T* v, const bool* ignore, T* out, T* probs, int64_t b_count, int64_t t, int64_t h, int64_t dh) {
  const T scale = static_cast<T>(1.0 / std::sqrt(static_cast<double>(dh)));
  const int64_t item = t * h * dh;
  at::parallel_for(0, b_count, std::max<int64_t>(1, 4096 / (t * t)), [&](int64_t begin, int64_t end) {
    std::vector<T> scores(t), local_probs(probs ? 0 : t * t);
    T* s = scores.data();
    for (int64_t b = begin; b < end; ++b) {
      const T* qb = q + b * item;
      const T* kb = k + b * item;
      const T* vb = v + b * item;
      T* ob = out + b * item;
      const bool* ib = ignore ? ignore + b * t : nullptr;
      for (int64_t head = 0; head < h; ++head) {
        // [T(query),T(key)]; without autograd a per-thread scratch row block instead of a saved tensor
        T* p = probs ? probs + ((b * h + head) * t) * t : local_probs.data();
        for (int64_t i = 0; i < t; ++i) {
          T max_score = -std::numeric_limits<T>::infinity();
          for (int64_t j = 0; j < t; ++j) {
            if (ib && ib[j]) {
              s[j] = -std::numeric_limits<T>::infinity();
              continue;
            }
            T dot = 0;
            const T* qi = qb + (i * h + head) * dh;
            const T* kj = kb + (j * h + head) * dh;
            for (int64_t c = 0; c < dh; ++c) dot += qi[c] * kj[c];
            s[j] = dot * scale;
            max_score = std::max(max_score, s[j]);
          }
          T total = 0;
          for (int64_t j = 0; j < t; ++j) {
            s[j] = (ib && ib[j]) ? T(0) : std::exp(s[j] - max_score);
            total += s[j];
          }
          T* oi = ob + (i * h + head) * dh;
          for (int64_t c = 0; c < dh; ++c) oi[c] = 0;
          for (int64_t j = 0; j < t; ++j) {
            const T w = s[j] / total;
            p[i * t + j] = w;
            if (w == 0) continue;
            const T* vj = vb + (j * h + head) * dh;
            for (int64_t c = 0; c < dh; ++c) oi[c] += w * vj[c];
          }
        }
      }
    }
  });
}

template <typename T>
void Backward(const T* q, const T* k, const T* v, const T* probs, const T* grad_out, T* dq, T* dk, T* dv, int64_t b_count, int64_t t,
              int64_t h, int64_t dh) {
  const T scale = static_cast<T>(1.0 / std::sqrt(static_cast<double>(dh)));
  const int64_t item = t * h * dh;
  at::parallel_for(0, b_count, std::max<int64_t>(1, 4096 / (t * t)), [&](int64_t begin, int64_t end) {
    std::vector<T> dp_buffer(t);
    T* dp = dp_buffer.data();
    for (int64_t b = begin; b < end; ++b) {
      const int64_t base = b * item;
      for (int64_t n = 0; n < item; ++n) dq[base + n] = dk[base + n] = dv[base + n] = 0;
      for (int64_t head = 0; head < h; ++head) {
        const T* p = probs + ((b * h + head) * t) * t;
        for (int64_t i = 0; i < t; ++i) {
          const T* go = grad_out + base + (i * h + head) * dh;
          // dP[i,j] = dO[i] . V[j];  dS[i,j] = P[i,j] (dP[i,j] - sum_j' P[i,j'] dP[i,j'])
          T weighted = 0;
          for (int64_t j = 0; j < t; ++j) {
            const T* vj = v + base + (j * h + head) * dh;
            T dot = 0;
            for (int64_t c = 0; c < dh; ++c) dot += go[c] * vj[c];
            dp[j] = dot;
            weighted += p[i * t + j] * dot;
          }
          const T* qi = q + base + (i * h + head) * dh;
          T* dqi = dq + base + (i * h + head) * dh;
          for (int64_t j = 0; j < t; ++j) {
            const T pij = p[i * t + j];
            if (pij == 0) continue;
            T* dvj = dv + base + (j * h + head) * dh;
            for (int64_t c = 0; c < dh; ++c) dvj[c] += pij * go[c];
            const T ds = pij * (dp[j] - weighted) * scale;
            const T* kj = k + base + (j * h + head) * dh;
            T* dkj = dk + base + (j * h + head) * dh;
            for (int64_t c = 0; c < dh; ++c) {
              dqi[c] += ds * kj[c];
              dkj[c] += ds * qi[c];
            }
          }
        }
      }
    }
  });
}

struct SmallAttentionFunction : torch::autograd::Function<SmallAttentionFunction> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in,
                               const torch::Tensor& ignore_in, bool keep) {
    const torch::Tensor q = q_in.contiguous(), k = k_in.contiguous(), v = v_in.contiguous();
    const int64_t b = q.size(0), t = q.size(1), h = q.size(2), dh = q.size(3);
    const torch::Tensor ignore = ignore_in.to(torch::kBool).contiguous();
    torch::Tensor out = torch::empty_like(q);
    // The probabilities are kept only for a backward pass: at inference they would be the largest
    // temporary of the whole render ([B,H,T,T]).
    torch::Tensor probs = keep ? torch::empty({b, h, t, t}, q.options()) : torch::Tensor();
    AT_DISPATCH_FLOATING_TYPES(q.scalar_type(), "SmallAttention", [&] {
      Forward<scalar_t>(q.data_ptr<scalar_t>(), k.data_ptr<scalar_t>(), v.data_ptr<scalar_t>(), ignore.data_ptr<bool>(),
                        out.data_ptr<scalar_t>(), keep ? probs.data_ptr<scalar_t>() : nullptr, b, t, h, dh);
    });
    if (keep) ctx->save_for_backward({q, k, v, probs});
    return out;
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &q = saved[0], &k = saved[1], &v = saved[2], &probs = saved[3];
    const torch::Tensor grad_out = grads[0].contiguous();
    torch::Tensor dq = torch::empty_like(q), dk = torch::empty_like(k), dv = torch::empty_like(v);
    AT_DISPATCH_FLOATING_TYPES(q.scalar_type(), "SmallAttentionBackward", [&] {
      Backward<scalar_t>(q.data_ptr<scalar_t>(), k.data_ptr<scalar_t>(), v.data_ptr<scalar_t>(), probs.data_ptr<scalar_t>(),
                         grad_out.data_ptr<scalar_t>(), dq.data_ptr<scalar_t>(), dk.data_ptr<scalar_t>(), dv.data_ptr<scalar_t>(), q.size(0),
                         q.size(1), q.size(2), q.size(3));
    });
    return {dq, dk, dv, torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor SmallAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& ignore) {
  // Projections made in bf16 (model/precision.h): the scores and their softmax are computed in float.
  if (q.scalar_type() == torch::kBFloat16 || k.scalar_type() == torch::kBFloat16 || v.scalar_type() == torch::kBFloat16)
    return SmallAttention(q.to(torch::kFloat), k.to(torch::kFloat), v.to(torch::kFloat), ignore);
  // Autograd inputs must be defined tensors: "no mask" is an all-false mask.
  const torch::Tensor mask = ignore.defined() ? ignore : torch::zeros({q.size(0), q.size(1)}, torch::TensorOptions().dtype(torch::kBool));
  // autograd::Function runs forward in no-grad mode, so whether a backward pass can follow is
  // decided here.
  const bool keep = torch::GradMode::is_enabled() && (q.requires_grad() || k.requires_grad() || v.requires_grad());
  return SmallAttentionFunction::apply(q, k, v, mask, keep);
}

}  // namespace sparsenvs
