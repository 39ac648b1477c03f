#pragma once
// Shared by the model tests: a tiny network configuration, source cameras on an arc around the
// origin, target rays between them, and the network with its encoded sources.
#include <ATen/Parallel.h>
#include <malloc.h>
#include <torch/torch.h>

#include <cmath>

#include "model/network.h"
#include "model/renderer.h"
#include "model/sampling.h"

namespace sparsenvs::fixtures {

// As the binary does (pipeline/cli/main.cc): keep freed memory instead of returning it to the
// kernel, which otherwise dominates the run time of many small training steps.
inline const bool kAllocatorTuned = [] {
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  mallopt(M_TOP_PAD, 256 << 20);
  return true;
}();

// LibTorch's thread count for a scope, restored when it ends.
class ThreadCount {
 public:
  explicit ThreadCount(int n) : saved_(at::get_num_threads()) { at::set_num_threads(n); }
  ~ThreadCount() { at::set_num_threads(saved_); }
  ThreadCount(const ThreadCount&) = delete;
  ThreadCount& operator=(const ThreadCount&) = delete;

 private:
  int saved_;
};

inline NetworkConfig TinyConfig() {
  NetworkConfig c;
  c.enc_channels_1 = 8, c.enc_channels_2 = 8, c.enc_channels_3 = 12, c.enc_channels_4 = 16;
  c.feature_transformer_layers = 1, c.feature_transformer_heads = 2;
  c.feature_dim = 8, c.fusion_dim = 16, c.fusion_layers = 1, c.fusion_heads = 2, c.ray_heads = 2;
  c.density_hidden = 16, c.color_hidden = 16, c.coarse_samples = 16, c.fine_samples = 16;
  return c;
}

// A camera at `centre` looking at `target`, OpenCV axes, world "up" +y.
inline void LookAt(const torch::Tensor& centre, const torch::Tensor& target, torch::Tensor* rotation, torch::Tensor* translation) {
  const auto options = centre.options();
  const torch::Tensor forward = torch::nn::functional::normalize(target - centre, torch::nn::functional::NormalizeFuncOptions().dim(0));
  torch::Tensor right = torch::cross(forward, torch::tensor({0.0, -1.0, 0.0}, options), 0);
  right = right / right.norm();
  const torch::Tensor down = torch::cross(forward, right, 0);
  *rotation = torch::stack({right, down, forward});
  *translation = -torch::matmul(*rotation, centre);
}

struct TestCameras {
  torch::Tensor intrinsics, rotation, translation;
};

// V cameras on an arc at distance 4 around the origin, all looking at it, W x H images.
inline TestCameras ArcCameras(int v, int width, int height, double scale, torch::Dtype dtype, double spread_deg = 40) {
  const auto options = torch::TensorOptions().dtype(dtype);
  std::vector<torch::Tensor> ks, rs, ts;
  for (int i = 0; i < v; ++i) {
    const double a = (v == 1 ? 0.0 : (i / (v - 1.0) - 0.5)) * spread_deg * M_PI / 180;
    torch::Tensor r, t;
    LookAt(torch::tensor({4 * std::sin(a), 0.3 * i, -4 * std::cos(a)}, options) * scale, torch::zeros({3}, options), &r, &t);
    ks.push_back(torch::tensor({{1.2 * width, 0.0, width / 2.0}, {0.0, 1.2 * width, height / 2.0}, {0.0, 0.0, 1.0}}, options));
    rs.push_back(r);
    ts.push_back(t);
  }
  return {torch::stack(ks), torch::stack(rs), torch::stack(ts)};
}

// Rays from a camera between the sources towards the origin region.
inline RayBatch TargetRays(int r, double scale, torch::Dtype dtype) {
  const auto options = torch::TensorOptions().dtype(dtype);
  torch::manual_seed(11);
  RayBatch rays;
  rays.origins = (torch::tensor({0.3, 0.2, -4.0}, options) * scale).expand({r, 3}).contiguous();
  rays.directions = torch::cat({(torch::rand({r, 2}).to(dtype) - 0.5) * 0.5, torch::ones({r, 1}, options)}, 1);
  rays.near = torch::full({r}, 2.5 * scale, options);
  rays.far = torch::full({r}, 6.0 * scale, options);
  return rays;
}

struct Fixture {
  Network network;
  SourceViews sources;
};

inline Fixture Build(int v, torch::Dtype dtype = torch::kFloat32, double scale = 1.0, NetworkConfig config = TinyConfig()) {
  torch::manual_seed(5);
  Fixture f{Network(config), {}};
  f.network->to(dtype);
  const TestCameras cams = ArcCameras(v, 40, 32, scale, dtype);
  torch::manual_seed(6);
  const torch::Tensor images = torch::rand({v, 3, 32, 40}).to(dtype);  // same values in every precision
  f.sources = f.network->Encode(images, cams.intrinsics, cams.rotation, cams.translation);
  return f;
}

inline SourceViews Subset(const SourceViews& s, const torch::Tensor& index) {
  SourceViews out;
  out.images = s.images.index_select(0, index);
  out.features = s.features.index_select(0, index);
  out.intrinsics = s.intrinsics.index_select(0, index);
  out.rotation = s.rotation.index_select(0, index);
  out.translation = s.translation.index_select(0, index);
  out.centres = s.centres.index_select(0, index);
  return out;
}

inline torch::Tensor SamplePoints(const RayBatch& rays, int n) {
  const torch::Tensor z = StratifiedDepths(rays.near, rays.far, n, true);
  return rays.origins.unsqueeze(1) + z.unsqueeze(-1) * rays.directions.unsqueeze(1);
}

inline bool AllFinite(const torch::Tensor& t) { return torch::isfinite(t).all().item<bool>(); }


}  // namespace sparsenvs::fixtures
