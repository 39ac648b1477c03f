#include "pipeline/train/distributed.h"

#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include <chrono>
#include <cstdlib>

#include "io/check.h"

namespace sparsenvs {
void DistributedOptions::FromEnvironment() {
  auto env = [](const char* name) -> const char* { return std::getenv(name); };
  try {
    if (world_size == 1 && env("WORLD_SIZE")) world_size = std::stoi(env("WORLD_SIZE"));
    if (rank == 0 && env("RANK")) rank = std::stoi(env("RANK"));
    if (master_port == 29500 && env("MASTER_PORT")) master_port = std::stoi(env("MASTER_PORT"));
  } catch (const std::exception&) {
    throw Error("WORLD_SIZE, RANK and MASTER_PORT must be integers");
  }
  if (master_addr == "127.0.0.1" && env("MASTER_ADDR")) master_addr = env("MASTER_ADDR");
}

void DistributedOptions::Check() const {
  if (world_size < 1) throw Error("--world-size must be at least 1");
  if (rank < 0 || rank >= world_size) throw Error(Msg() << "--rank " << rank << " is not in [0, " << world_size << ")");
  if (master_port < 1 || master_port > 65535) throw Error("--master-port must be in [1, 65535]");
  if (timeout_s < 1) throw Error("--dist-timeout must be at least 1 second");
}

struct Distributed::Group {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
};

Distributed::Distributed(const DistributedOptions& options) : options_(options), group_(std::make_unique<Group>()) {
  options.Check();
  if (options.world_size == 1) return;
  const auto timeout = std::chrono::seconds(options.timeout_s);
  try {
    c10d::TCPStoreOptions store;
    store.port = static_cast<uint16_t>(options.master_port);
    store.isServer = options.rank == 0;
    store.numWorkers = options.world_size;
    store.waitWorkers = true;
    store.timeout = timeout;
    group_->store = c10::make_intrusive<c10d::TCPStore>(options.master_addr, store);
    auto gloo = c10d::ProcessGroupGloo::Options::create();
    gloo->timeout = timeout;
    gloo->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname(options.master_addr == "localhost" ? "127.0.0.1" : options.master_addr));
    group_->gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(group_->store, options.rank, options.world_size, gloo);
  } catch (const std::exception& e) {
    throw Error(Msg() << "rank " << options.rank << ": cannot join the " << options.world_size << " ranks at " << options.master_addr << ":"
                      << options.master_port << " (" << FirstLine(e.what()) << ")");
  }
}

Distributed::~Distributed() = default;

std::pair<int64_t, int64_t> Distributed::Share(int64_t n) const {
  SNV_CHECK(n % options_.world_size == 0) << n << " items over " << options_.world_size << " ranks";
  const int64_t each = n / options_.world_size;
  return {each * options_.rank, each * (options_.rank + 1)};
}

void Distributed::AverageGradients(const std::vector<torch::Tensor>& parameters) {
  if (options_.world_size == 1) return;
  // One flat buffer: one all-reduce per step instead of one per parameter.
  std::vector<torch::Tensor> grads;
  for (const torch::Tensor& p : parameters)
    grads.push_back(p.grad().defined() ? p.grad().reshape({-1}) : torch::zeros({p.numel()}, p.options()));
  std::vector<torch::Tensor> flat = {torch::cat(grads)};
  Sum(flat[0]);
  flat[0].div_(options_.world_size);
  int64_t offset = 0;
  for (const torch::Tensor& p : parameters) {
    // Assigned even where this rank had no gradient, so that every rank takes the same step.
    p.mutable_grad() = flat[0].narrow(0, offset, p.numel()).view_as(p).clone();
    offset += p.numel();
  }
}

void Distributed::Sum(torch::Tensor& values) {
  if (options_.world_size == 1) return;
  std::vector<torch::Tensor> tensors = {values};
  try {
    group_->gloo->allreduce(tensors)->wait();
  } catch (const std::exception& e) {
    throw Error(Msg() << "rank " << options_.rank << ": lost contact with the other ranks (" << FirstLine(e.what()) << ")");
  }
}

}  // namespace sparsenvs
