#include "model/bilinear.h"

#include <ATen/Parallel.h>

#include <cmath>

namespace sparsenvs {
namespace F = torch::nn::functional;
namespace {

torch::Tensor GridSampleLookup(const torch::Tensor& maps, const torch::Tensor& pixels, const torch::Tensor& valid, double width,
                               double height) {
  torch::Tensor grid = torch::stack({pixels.select(2, 0) * (2.0 / width) - 1, pixels.select(2, 1) * (2.0 / height) - 1}, -1);
  grid = torch::where(valid.unsqueeze(-1), grid, torch::full_like(grid, -2.0));  // invalid: off the map
  const torch::Tensor sampled = F::grid_sample(maps, grid.unsqueeze(1),
                                               F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false));
  return sampled.squeeze(2).permute({2, 0, 1});  // [V,C,1,M] -> [M,V,C]
}

template <typename T>
void Gather(const torch::Tensor& maps, const torch::Tensor& pixels, const torch::Tensor& valid, double width, double height,
            torch::Tensor& out) {
  const int64_t views = maps.size(0), channels = maps.size(1), h = maps.size(2), w = maps.size(3), m = pixels.size(1);
  const int64_t sv = maps.stride(0), sc = maps.stride(1), sy = maps.stride(2), sx = maps.stride(3);
  const T* map = maps.data_ptr<T>();
  const T* px = pixels.data_ptr<T>();
  const bool* ok = valid.data_ptr<bool>();
  T* dst = out.data_ptr<T>();
  // Map coordinates of a pixel position, as grid_sample unnormalises with align_corners = false.
  const T scale_x = static_cast<T>(w / width), scale_y = static_cast<T>(h / height);
  at::parallel_for(0, m, 256, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      for (int64_t v = 0; v < views; ++v) {
        T* row = dst + (i * views + v) * channels;
        for (int64_t c = 0; c < channels; ++c) row[c] = 0;
        if (!ok[v * m + i]) continue;
        const T x = px[(v * m + i) * 2] * scale_x - T(0.5), y = px[(v * m + i) * 2 + 1] * scale_y - T(0.5);
        const T fx = std::floor(x), fy = std::floor(y);
        const int64_t x0 = static_cast<int64_t>(fx), y0 = static_cast<int64_t>(fy);
        const T ax = x - fx, ay = y - fy;
        const T weights[4] = {(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay};
        for (int corner = 0; corner < 4; ++corner) {
          const int64_t cx = x0 + (corner & 1), cy = y0 + (corner >> 1);
          if (cx < 0 || cx >= w || cy < 0 || cy >= h) continue;  // zero padding
          const T weight = weights[corner];
          const T* src = map + v * sv + cy * sy + cx * sx;
          for (int64_t c = 0; c < channels; ++c) row[c] += weight * src[c * sc];
        }
      }
    }
  });
}

}  // namespace

torch::Tensor BilinearLookup(const torch::Tensor& maps, const torch::Tensor& pixels, const torch::Tensor& valid, double width,
                             double height) {
  if (torch::GradMode::is_enabled() && maps.requires_grad()) return GridSampleLookup(maps, pixels, valid, width, height);
  TORCH_CHECK(maps.dim() == 4 && pixels.dim() == 3 && pixels.size(2) == 2 && valid.dim() == 2, "BilinearLookup: bad shapes");
  TORCH_CHECK(pixels.size(0) == maps.size(0) && valid.size(0) == maps.size(0) && valid.size(1) == pixels.size(1),
              "BilinearLookup: views and samples must agree");
  const torch::Tensor p = pixels.to(maps.scalar_type()).contiguous();
  const torch::Tensor ok = valid.to(torch::kBool).contiguous();
  torch::Tensor out = torch::empty({pixels.size(1), maps.size(0), maps.size(1)}, maps.options());
  AT_DISPATCH_FLOATING_TYPES(maps.scalar_type(), "BilinearLookup", [&] { Gather<scalar_t>(maps, p, ok, width, height, out); });
  return out;
}

torch::Tensor ChannelsLastForLookup(const torch::Tensor& maps) { return maps.contiguous(torch::MemoryFormat::ChannelsLast); }

}  // namespace sparsenvs
