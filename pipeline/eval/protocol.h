#pragma once
// Rendering one evaluation target from its sources under a configuration, and scoring it: the core
// shared by eval-llff/eval-blender, `eval` on a workspace and `bench`.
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

// The shipped weights every command renders with unless told otherwise (relative to the repository):
// the mean of the shipped run's step-20001 weights and of its five branches with the same network
// (examples/weights/AVERAGE_COMMAND.sh; docs/experiments.md, "Averaged weights"), grown with a position code for
// the ray attention and trained on 16000 steps (docs/experiments.md, "Positions on the ray"), then
// 6000 steps more with 60 procedural assemblies among the scenes and 6000 more with 200 of them
// rendered at 400x400 (examples/weights/DEFAULT_COMMAND.sh; docs/training.md, whose lineage says
// where git keeps the intermediate copies).
constexpr char kDefaultCheckpoint[] = "examples/weights/default/pixels400_schedule.ckpt";

// Where `cmake --install` puts the default weights, relative to the prefix (the binary is in bin/).
constexpr char kInstalledWeightsDir[] = "share/sparsenvs/weights";

// The weights file a command was given, as an absolute path, so that a workspace's stages can be
// run from any directory. The default (kDefaultCheckpoint, relative) is looked for in the current
// directory, then beside an installed binary (<prefix>/bin/sparsenvs finds
// <prefix>/share/sparsenvs/weights/<file>), then in the source tree the binary was built from. A path
// that is not found is returned as given, for the caller's "not found" error.
std::string LocateWeights(const std::string& path);

// What a configuration may change besides the weights.
struct ProtocolConfig {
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

// An evaluation scene of docs/design.md §5 in memory: LLFF at images_8 (test views index % 8 == 0) or
// Blender at 400 x 400 on white (transforms_test.json), with its test and candidate source views.
struct ProtocolScene {
  TrainingScene data;
  bool llff = true;
  std::vector<int> test, train;
  // The protocol's sources for a test view: the `count` nearest train views, by camera-centre
  // distance (LLFF) or viewing-direction angle (Blender) whatever the scene's kind: an LLFF folder of
  // an inward-facing capture still follows the LLFF rule.
  std::vector<int> SourcesFor(int target, int count = 3) const {
    return NearestViews(data, target, train, count, llff ? Nearness::kCentreDistance : Nearness::kViewAngle);
  }
  // The sparse-input protocol's sources, the same for every test view (RegNeRF's choice, which
  // FreeNeRF, FSGS and their peers report on). LLFF: of the train views in file order, those at
  // round(linspace(0, n - 1, count)), rounding halves to even as Python's round does. Blender:
  // the first `count` of DietNeRF's fixed list of transforms_train.json frames (26, 86, 2, 55, 75,
  // 93, 16, 73), spread around the object; a scene with fewer train frames than that list needs
  // takes the LLFF rule over its train frames. Throws Error when the scene has fewer than `count`
  // candidates or no test view.
  std::vector<int> FixedSources(int count) const;
  // The sources of a test view under `config`: FixedSources(source_views) or SourcesFor.
  std::vector<int> Sources(int target, const ProtocolConfig& config) const {
    return config.fixed_sources ? FixedSources(config.source_views) : SourcesFor(target, config.source_views);
  }
};

// The indices round(linspace(0, n - 1, count)) of the sparse-input protocol, halves rounded to
// even (Python's round). Needs 1 <= count <= n.
std::vector<int> SpreadIndices(int n, int count);

// How eval-llff / eval-blender choose each test view's sources: "nearest3" (each its own 3 nearest
// views), "sparse3" or "sparse2" (the same 3 or 2 for all, FixedSources).
struct SourceProtocol {
  std::string name = "nearest3";
  bool fixed() const { return name != "nearest3"; }
  int count() const { return name == "sparse2" ? 2 : 3; }
};
// Throws Error naming the three when `name` is none of them.
SourceProtocol ParseSourceProtocol(const std::string& name);
// The longest side an LLFF folder without images_8/ is scored at: that of LLFF's images_8 (504x378).
constexpr int kProtocolMaxSize = 504;
// protocol: "llff" (images_8/ when the folder has it, else its images at most kProtocolMaxSize on
// the longest side) or "blender" (400x400).
ProtocolScene LoadProtocolScene(const std::string& dir, const std::string& protocol);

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
                      const ProtocolConfig& config, FeatureCache* cache, Profile* profile = nullptr);
// RenderView, scored against the view's image.
ViewResult RenderTarget(Network& network, const TrainingScene& scene, int target, const std::vector<int>& sources,
                        const ProtocolConfig& config, FeatureCache* cache, Profile* profile = nullptr);

}  // namespace sparsenvs
