#pragma once
// Rendering one view of a scene from chosen sources under a configuration, and scoring it against
// the view's image: the core of `render`, eval-llff / eval-blender, `eval` and `bench`.
#include <functional>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include <opencv2/core.hpp>

#include "model/renderer.h"
#include "pipeline/render/render_image.h"
#include "pipeline/render/training_data.h"

namespace sparsenvs {

// Sources are encoded at twice their size unless told otherwise: the feature maps are then at H/2 of
// the image instead of H/4. Measured with the shipped weights (docs/experiments.md, "Finer feature maps"): fern
// +0.51 dB and lego's first 5 test views +0.31 dB with full-resolution rays; fern's raw photos
// +0.08 dB and beer (a training scene held out of the batches) -0.02 dB with half-resolution rays.
// Training keeps its own --feature-scale (1 by default).
constexpr double kDefaultFeatureScale = 2;

// What a view's render may change besides the weights.
struct ViewConfig {
  RenderOptions render;
  int source_views = 3;
  // The same source_views sources for every target, spread over the capture
  // (ProtocolScene::FixedSources: the sparse-input protocol), instead of each target's nearest.
  bool fixed_sources = false;
  double feature_scale = kDefaultFeatureScale;  // sources are encoded at this multiple of their size (EncodeView)
  double render_scale = 1;   // rays are cast at this fraction of the resolution; the image is upsampled to score it
  // Also render the target in the mirrored scene (MirroredView of the target and its sources), flip
  // that render back and average the two: a test-time ensemble at twice the cost.
  bool mirror_average = false;
  int threads = 0;           // LibTorch intra-op threads; 0 leaves the setting alone
  int chunk_rays = 1024;  // larger chunks are no faster here and hold gigabytes of temporaries
  SurfaceGuide guide;     // with render.surface_samples > 0: how the surface intervals are found
  // Called after each chunk of rays with the fraction of the image done (progress display).
  std::function<void(double)> progress;
};

struct ViewResult {
  std::string name;
  std::vector<int> sources;
  cv::Mat rgb, depth, truth;  // CV_32FC3 / CV_32F / CV_32FC3 at the scene's resolution
  cv::Mat opacity;            // CV_32F: the rays' accumulated weight
  double near = 0, far = 0;
  double psnr = 0, ssim = 0;
  double seconds = 0;          // encoding the sources + rendering
  double samples_per_ray = 0;  // samples the network fused per ray
};

// The feature map of a view's image encoded at `feature_scale` times its size (ResizeForEncoder). -> [d,h,w]
torch::Tensor EncodeView(Network& network, const TrainingView& view, double feature_scale);

// Encoded source feature maps per (view, feature scale, mirrored): each source is encoded once per
// scene. `mirrored`: the scene's views named by `views` are MirroredView copies of the cached scene's.
class FeatureCache {
 public:
  SourceViews Sources(Network& network, const TrainingScene& scene, const std::vector<int>& views, double feature_scale,
                      bool mirrored = false);
  void Put(int view, double feature_scale, const torch::Tensor& features, bool mirrored = false) {
    cache_[{view, feature_scale, mirrored}] = features;
  }
  void Clear() { cache_.clear(); }

 private:
  std::map<std::tuple<int, double, bool>, torch::Tensor> cache_;
};

// Renders scene.views[target] (at its camera's size) from `sources`; truth, psnr and ssim stay
// empty. profile, if set, accumulates the seconds of each part of the network (see NetworkImpl::profile).
ViewResult RenderView(Network& network, const TrainingScene& scene, int target, const std::vector<int>& sources,
                      const ViewConfig& config, FeatureCache* cache, Profile* profile = nullptr);
// RenderView, scored against the view's image.
ViewResult RenderTarget(Network& network, const TrainingScene& scene, int target, const std::vector<int>& sources,
                        const ViewConfig& config, FeatureCache* cache, Profile* profile = nullptr);

}  // namespace sparsenvs
