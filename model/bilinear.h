#pragma once

#include <torch/torch.h>

namespace sparsenvs {

// Bilinear lookup of per-view maps at pixel positions, zero outside the map and where valid is
// false. maps [V,C,h,w] cover the extent of a width x height image (pixel centres at +0.5 at any
// map resolution: grid_sample's align_corners = false); pixels [V,M,2] (u, v); valid [V,M] bool.
// Returns [M,V,C]. Without autograd on the maps it reads them through their strides in our own
// kernel: with the maps channels-last (ChannelsLastForLookup) a lookup reads 4 runs of C
// contiguous values instead of 4 values from each of C planes, which matters once the maps
// outgrow the cache (docs/design.md §6). With autograd it is grid_sample.
torch::Tensor BilinearLookup(const torch::Tensor& maps, const torch::Tensor& pixels, const torch::Tensor& valid, double width,
                             double height);

// The same values stored channels-last, for many lookups into the same maps.
torch::Tensor ChannelsLastForLookup(const torch::Tensor& maps);

}  // namespace sparsenvs
