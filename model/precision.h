#pragma once
// Matrix products in bfloat16 (CPU autocast) for inference. On CPUs with AVX-512 BF16, LibTorch's
// bf16 products run on oneDNN at several times the float rate for the network's small (D = 32)
// layers; everything that is not a listed product (softmax, sums, the volume rendering) stays in
// the precision of its inputs, and the renderer composites in float. Measured here, the casts and
// the bf16 layer norms cost more than the products save, and colours move (docs/benchmarks.md,
// "bf16 matrix products"): a switch of `bench`, off.
#include <torch/torch.h>

namespace sparsenvs {

// Whether this CPU executes bf16 dot products natively (AVX-512 BF16). Elsewhere bf16 products
// would be emulated and slower than float: callers fall back to float.
bool CpuHasBf16Products();

// While it lives, the calling thread's matrix products (linear, matmul, conv) run in bf16 when
// `on`; does nothing otherwise. Autocast state is per thread: each worker thread needs its own.
class Bf16Products {
 public:
  explicit Bf16Products(bool on);
  ~Bf16Products();
  Bf16Products(const Bf16Products&) = delete;
  Bf16Products& operator=(const Bf16Products&) = delete;

 private:
  bool on_ = false, was_enabled_ = false;
  at::ScalarType was_dtype_ = at::kBFloat16;
};

}  // namespace sparsenvs
