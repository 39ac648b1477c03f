#pragma once
// The views of a splat fit (finetune --method splats): what it starts from (Gaussians back-projected
// from the network's depth at the sources and at pseudo-views between and around them), what it is
// fitted to (the photos, and the network's renders of the pseudo-views), and a view rendered from it.
#include <string>
#include <vector>

#include "io/camera.h"
#include "model/network.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/stages/splat_fit.h"

namespace sparsenvs {

struct SplatSeedOptions {
  double render_scale = 0.5;  // the network renders the seeds' depth and the pseudo-views at this scale
  int source_stride = 2;      // a Gaussian per this many pixels each way at the sources
  int pseudo_stride = 4;      // and at the pseudo-views
  double min_alpha = 0.5;     // where the network's opacity is at least this
  double opacity = 0.5;       // the seeds' initial opacity
  double scale = 0.6;         // their standard deviation, in pixel spacings (stride x depth / focal)
  int pseudo_views = 12;       // poses of the render stage's camera path through the sources (0: none)
};

struct SplatSeed {
  std::vector<FitView> views;  // the sources (held-out patches masked), then the pseudo-views
  Splats splats;
  double extent = 1;  // 1.1 x the largest distance of a source's centre from their mean (3D Gaussian splatting's)
  double seconds = 0;
};

// `scene`: the source views at the working resolution, their held-out patches in supervision.trainable
// (HoldOutPatches). Nothing of a held-out patch's pixels reaches the fit, so that the held-out check
// is fair: the network first renders each source from the others, and that render replaces the
// source's patch in the images the network then draws the seeds and the pseudo-views from; the
// photo loss masks the patch.
SplatSeed SeedSplats(Network& network, const TrainingScene& scene, const ViewConfig& config, const SplatSeedOptions& options);

// The pseudo-views' poses: `count` frames of the render stage's "auto" camera path through the
// sources (CameraPath: a spiral around them for forward-facing scenes, an orbit for object scenes).
std::vector<Rigid3> PseudoPoses(const TrainingScene& scene, int count);

SplatCamera ToSplatCamera(const Camera& camera, const Rigid3& cam_from_world, double near);

// A view rendered from splats: CV_32FC3 RGB, the expected depth (CV_32F, 0 where nothing was hit)
// and the opacity, as the network's renders give them.
struct SplatView {
  cv::Mat rgb, depth, opacity;
  double seconds = 0;
};
SplatView RenderSplatView(const Splats& splats, const Camera& camera, const Rigid3& cam_from_world, double near,
                          const std::array<float, 3>& background);

// The seed's views (cameras, images, masks, depth targets) as a checkpoint ("views/<i>/rgb", ...,
// meta "views") and back; reading refuses a checkpoint that does not hold them, naming `origin`.
void PutFitViews(const std::vector<FitView>& views, Checkpoint* checkpoint);
std::vector<FitView> GetFitViews(const Checkpoint& checkpoint, const std::string& origin);

}  // namespace sparsenvs
