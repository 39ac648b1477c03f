// Which BLAS LibTorch's matrix products bind to in a binary that links the whole pipeline (Ceres
// included, whose Debian package names ATLAS's libraries). ATLAS ran our training steps at half
// the speed; model/CMakeLists.txt puts OpenBLAS first.
#include <dlfcn.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "model/blas.h"
#include "pipeline/sfm/sfm.h"

namespace sparsenvs {
namespace {

TEST(BlasTest, SgemmBindsToOpenBlas) {
  // Keep the sfm code (and with it Ceres and its BLAS libraries) in this binary, as in the CLI.
  volatile auto keep_sfm = &RunSfm;
  ASSERT_NE(keep_sfm, nullptr);
  // Independently of BoundBlas: the process-wide sgemm_ must be the one OpenBLAS itself exports.
  void* const openblas = dlopen("libopenblas.so.0", RTLD_LAZY | RTLD_NOLOAD);
  ASSERT_NE(openblas, nullptr) << "libopenblas.so.0 is not loaded into this binary";
  void* const own = dlsym(openblas, "sgemm_");
  ASSERT_NE(own, nullptr);
  EXPECT_EQ(dlsym(RTLD_DEFAULT, "sgemm_"), own) << "sgemm_ binds to " << BoundBlas().library;
  EXPECT_EQ(dlsym(RTLD_DEFAULT, "dgemm_"), dlsym(openblas, "dgemm_"));
  dlclose(openblas);

  const BlasBinding bound = BoundBlas();
  EXPECT_EQ(bound.openblas_config.rfind("OpenBLAS", 0), 0u) << bound.library;
  EXPECT_NE(DescribeBlas(bound).find("libopenblas"), std::string::npos) << DescribeBlas(bound);
}

TEST(BlasTest, SetBlasThreadsSetsTheBoundOpenBlasThreadCount) {
  using GetFn = int (*)();
  void* const openblas = dlopen("libopenblas.so.0", RTLD_LAZY | RTLD_NOLOAD);
  ASSERT_NE(openblas, nullptr);
  const auto get = reinterpret_cast<GetFn>(dlsym(openblas, "openblas_get_num_threads"));
  ASSERT_NE(get, nullptr);
  const int before = get();
  for (int threads : {1, 2, 1}) {
    ASSERT_TRUE(SetBlasThreads(threads));
    EXPECT_EQ(get(), threads);
    EXPECT_EQ(BoundBlas().threads, threads);
  }
  EXPECT_NE(DescribeBlas(BoundBlas()).find(", 1 thread"), std::string::npos) << DescribeBlas(BoundBlas());
  SetBlasThreads(before);
  dlclose(openblas);
}

TEST(BlasTest, MatmulThroughTheBoundBlasIsExact) {
  // Small integers are exact in float: a wrong binding (e.g. a mismatched Fortran interface)
  // would show as a wrong product, not just a slow one.
  const torch::Tensor a = torch::arange(0, 64 * 48, torch::kFloat32).remainder(7).reshape({64, 48});
  const torch::Tensor b = torch::arange(0, 48 * 80, torch::kFloat32).remainder(5).reshape({48, 80});
  const torch::Tensor reference = torch::matmul(a.to(torch::kInt64), b.to(torch::kInt64)).to(torch::kFloat32);
  EXPECT_TRUE(torch::equal(torch::matmul(a, b), reference));
  EXPECT_TRUE(torch::equal(torch::matmul(a, b.transpose(0, 1).contiguous().transpose(0, 1)), reference));
}

}  // namespace
}  // namespace sparsenvs
