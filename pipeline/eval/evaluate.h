#pragma once
// The evaluation protocol of docs/design.md §5 on LLFF and Blender scenes: which views are rendered, at
// which resolution, from which sources; per-view PNGs, metrics.json and per_view.csv.
#include <string>

#include "pipeline/eval/protocol.h"

namespace sparsenvs {

struct EvalOptions {
  std::string scene;       // LLFF folder (poses_bounds.npy + images_8/) or Blender folder
  std::string protocol;    // "llff" or "blender"
  std::string sources = "nearest3";  // how test views get their sources (SourceProtocol: nearest3, sparse3, sparse2)
  std::string checkpoint = kDefaultCheckpoint;
  std::string out;         // default: eval/<protocol>_<scene folder name>[_<sources> unless nearest3]
  int max_views = 0;       // 0: every test view of the protocol; N: the first N (a quick look, not the protocol)
  int coarse_samples = 0;  // 0: the checkpoint's
  int fine_samples = -1;   // -1: the checkpoint's
  // Sampling where the surface is (RenderOptions, RenderImage), as `render` samples; 0: off, the
  // checkpoint's coarse + fine samples.
  int surface_samples = 24, surface_context = 16;
  double surface_scale = 0.25;                   // SurfaceGuide::scale
  double render_scale = 1;  // rays at this fraction of the resolution, upsampled before scoring (not the protocol when < 1)
  double feature_scale = kDefaultFeatureScale;  // sources encoded at this multiple of their size (the images scored stay the protocol's)
  bool mirror_average = false;  // also render each target in the mirrored scene and average (ViewConfig)
  int chunk_rays = 1024;
  // The rendered depth scored against a many-photo reconstruction's points (depth_points.h): "auto"
  // (<scene>/sparse/0 when the folder has one, as `prepare` writes it), "off", or a COLMAP model folder.
  std::string depth_points = "auto";
  void Check() const;      // throws sparsenvs::Error
};

struct EvalSummary {
  int views = 0;
  double psnr = 0, ssim = 0, seconds_per_view = 0, rays_per_second = 0;
  int depth_points = 0;  // points the depth was scored at, over every view (0: no reference)
  double depth_median_abs_rel = 0, depth_within_10_percent = 0;
  std::string out;
};

// LLFF: images_8 (504 x 378), test views index % 8 == 0, sources the 3 nearest remaining views by
// camera-centre distance. Blender: 400 x 400 (area-downsampled, on white), test views from
// transforms_test.json, sources the 3 train views nearest in viewing direction. With sources
// sparse3 / sparse2 every test view has the same sources instead (ProtocolScene::FixedSources).
EvalSummary Evaluate(const EvalOptions& options);

}  // namespace sparsenvs
