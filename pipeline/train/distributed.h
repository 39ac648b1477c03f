#pragma once
// Data-parallel training over LibTorch's c10d: a TCP store for the rendezvous and a Gloo process
// group for the all-reduces (CPU; the project's LibTorch has no CUDA, so no NCCL here). Every rank
// draws the same global batch and renders its own contiguous share of the rays; gradients are
// summed across ranks and divided by the world size, which equals the gradient of the global
// batch's mean loss.
#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

namespace sparsenvs {

struct DistributedOptions {
  int world_size = 1;
  int rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  int timeout_s = 300;  // a peer silent this long (or gone) ends the run with an error
  // WORLD_SIZE, RANK, MASTER_ADDR, MASTER_PORT from the environment, for fields left at their defaults.
  void FromEnvironment();
  void Check() const;  // throws sparsenvs::Error
};

class Distributed {
 public:
  explicit Distributed(const DistributedOptions& options);  // blocks until every rank has joined
  ~Distributed();
  Distributed(const Distributed&) = delete;
  Distributed& operator=(const Distributed&) = delete;

  int rank() const { return options_.rank; }
  int world_size() const { return options_.world_size; }
  bool is_root() const { return options_.rank == 0; }
  // The [begin, end) share of `n` items this rank takes (n must divide evenly).
  std::pair<int64_t, int64_t> Share(int64_t n) const;
  // Sums each parameter's gradient over the ranks and divides by the world size, in place.
  void AverageGradients(const std::vector<torch::Tensor>& parameters);
  // Element-wise sum over the ranks (a small float64 tensor of statistics), in place.
  void Sum(torch::Tensor& values);

 private:
  struct Group;
  DistributedOptions options_;
  std::unique_ptr<Group> group_;
};

}  // namespace sparsenvs
