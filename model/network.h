#pragma once
// The generalizable renderer of docs/design.md §4: per-sample features from every source view, a ViT over
// views, attention along the ray, a density MLP and colour as a softmax blend of source colours.
#include <torch/torch.h>

#include <map>
#include <string>

#include "model/attention.h"
#include "model/feature_net.h"
#include "model/network_config.h"

namespace sparsenvs {

struct FusionWeights;   // model/fused_kernels.h
struct DensityWeights;  // model/fused_kernels.h
struct ColourWeights;   // model/fused_kernels.h

// Undistorted pinhole source views, as tensors. All share one image size.
struct SourceViews {
  torch::Tensor images;       // [V,3,H,W] in [0,1]
  torch::Tensor features;     // [V,d,h,w] from the feature net (computed once per scene)
  torch::Tensor intrinsics;   // [V,3,3] K at the images' resolution, pixel centres at +0.5
  torch::Tensor rotation;     // [V,3,3] cam_from_world
  torch::Tensor translation;  // [V,3]   cam_from_world
  torch::Tensor centres;      // [V,3]   camera centres in world coordinates
  int64_t num_views() const { return images.size(0); }
};

// Where M samples land in V views. valid: in front of the camera (beyond a scale-free angle from
// the image plane) and inside the image.
struct Projection {
  torch::Tensor pixels;  // [V,M,2] (u, v) in pixels
  torch::Tensor valid;   // [V,M] bool
};
Projection ProjectToViews(const SourceViews& sources, const torch::Tensor& points);  // points: [M,3]

struct SampleOutput {
  torch::Tensor sigma;        // [R,N] >= 0; exactly 0 where no source view sees the sample
  torch::Tensor rgb;          // [R,N,3]
  torch::Tensor view_count;   // [R,N] number of source views that see each sample
};

// What the view fusion (eqs. 2-3) and the colour head (eqs. 6-7) give for each sample. Neither looks at
// the other samples of its ray, so a sample's record can be computed once and reused by every pass
// that contains it.
struct SampleFeatures {
  torch::Tensor fused;  // [M,D] fused token; 0 where no view sees the sample
  torch::Tensor rgb;    // [M,3] blended source colour; 0 where no view sees the sample
  torch::Tensor count;  // [M]   number of source views that see the sample (float)
};

// Seconds spent per part of the forward pass, accumulated while NetworkImpl::profile points here
// (summed over the threads when several render tiles at once).
using Profile = std::map<std::string, double>;

// position [R,N] -> [R,N,2F]: sin(2^k pi t) for k < F, then cos(2^k pi t).
torch::Tensor RayPositionCode(const torch::Tensor& position, int frequencies);

struct NetworkImpl : torch::nn::Module {
  explicit NetworkImpl(const NetworkConfig& config);

  // Runs the feature net on the source images and packs the cameras.
  SourceViews Encode(const torch::Tensor& images, const torch::Tensor& intrinsics, const torch::Tensor& rotation,
                     const torch::Tensor& translation);
  // points: [R,N,3] world samples of R rays, directions: [R,3] the rays' directions -> SampleOutput.
  // position [R,N]: the samples' positions on their rays (SamplePositions), needed where
  // config.ray_position_frequencies > 0 and ignored otherwise.
  SampleOutput forward(const SourceViews& sources, const torch::Tensor& points, const torch::Tensor& directions,
                       const torch::Tensor& position = {});
  // eqs. (2-3, 6-7) for M samples: points [M,3], directions [M,3] of their rays. skip_unseen: run the
  // fusion and colour head only on samples some view sees (the result is the same). active [M] bool,
  // if defined: samples where it is false are treated as seen by no view.
  SampleFeatures FuseSamples(const SourceViews& sources, const torch::Tensor& points, const torch::Tensor& directions,
                             bool skip_unseen = true, const torch::Tensor& active = {});
  // eqs. (4-5): density of each sample from the fused tokens of its ray. fused: [R,N,D], count: [R,N],
  // position: as for forward -> sigma [R,N], exactly 0 where count == 0.
  torch::Tensor Density(const torch::Tensor& fused, const torch::Tensor& count, const torch::Tensor& position = {});

  // The view fusion's weights as the fused kernel (model/fused_kernels.h) takes them; views into the
  // parameters, not copies. The network must use ViT layers with a class token.
  FusionWeights FusionWeightsForKernel() const;
  // The ray attention's, its norm's and the density MLP's, as the fused density kernel takes them.
  DensityWeights DensityWeightsForKernel() const;
  // color_in's and the colour MLP's, as the fused colour kernel takes them.
  ColourWeights ColourWeightsForKernel() const;

  Profile* profile = nullptr;

 private:
  SampleFeatures FuseProjected(const SourceViews& sources, const torch::Tensor& points, const torch::Tensor& directions,
                               const Projection& projection);
  // FuseProjected's steps: what the views see, the fused token (eq. 3 and the ViT), the colour (eqs. 6-7).
  struct ViewStatistics;
  ViewStatistics Statistics(const SourceViews& sources, const Projection& projection);
  torch::Tensor FuseViews(const ViewStatistics& st, const SourceViews& sources, const torch::Tensor& points,
                          const torch::Tensor& directions);
  // Whether FuseViews, Density and BlendColours run in the fused kernels (model/fused_kernels.h)
  // for these inputs.
  bool FusedFusionApplies(const ViewStatistics& st) const;
  bool FusedDensityApplies(const torch::Tensor& tokens) const;
  bool FusedColourApplies(const ViewStatistics& st) const;
  torch::Tensor BlendColours(const ViewStatistics& st, const SourceViews& sources, const torch::Tensor& points,
                             const torch::Tensor& directions);

 public:

  NetworkConfig config;
  FeatureNet feature_net{nullptr};
  torch::nn::Linear fusion_in{nullptr};  // eq. (3) input: [f || mean || var (|| colour - mean || mean || spread)] -> D
  torch::Tensor class_token;             // [1,1,D]
  torch::nn::ModuleList fusion_layers{nullptr};
  torch::nn::Linear ray_position{nullptr};  // code of a sample's position on its ray -> D (ray_position_frequencies > 0)
  SelfAttention ray_attention{nullptr};     // eq. (4)
  torch::nn::LayerNorm ray_norm{nullptr};
  torch::nn::Sequential density_mlp{nullptr};  // eq. (5)
  torch::nn::Linear color_in{nullptr};         // eq. (6) input: [f || mean || var || delta_d (|| colour - mean || mean || spread)] -> hidden
  torch::nn::Sequential color_mlp{nullptr};
};
TORCH_MODULE(Network);

}  // namespace sparsenvs
