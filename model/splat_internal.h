#pragma once
// Internal to the splat rasteriser (model/splat_project.cc, model/splat_raster.cc): one Gaussian's
// projection in fp64, and the per-Gaussian gradients the tiles hand to the projection's backward pass.
#include <vector>

#include "model/splats.h"

namespace sparsenvs::splat_detail {

inline constexpr double kDilation = 0.3;  // px^2 added to the 2-D covariance's diagonal

struct Geometry {
  double t[3];                 // camera-space centre
  double dir[3], dir_norm;     // unit direction from the camera centre, and the distance
  double q[4], q_norm;         // normalised quaternion, and the stored one's norm
  double R[9], scale[3], M[9], sigma3[9];
  bool in_front = false, clip_x = false, clip_y = false;
  double jx = 0, jy = 0;       // the Jacobian's x and y (clamped to the view's margin)
  double T[6];                 // J W
  double A = 0, B = 0, C = 0;  // 2-D covariance [[A, B], [B, C]], dilated
  double u = 0, v = 0;
};
Geometry GaussianGeometry(const Splats& splats, size_t i, const SplatCamera& camera);

// Per Gaussian: dL/du, dL/dv, dL/d(conic a, b, c), dL/d(sigmoid opacity), dL/d(r, g, b), dL/d(depth).
enum FootprintGrad { kGradU, kGradV, kGradA, kGradB, kGradC, kGradOpacity, kGradR, kGradG, kGradBlue, kGradDepth, kFootprintGrads };
struct FootprintGrads {
  std::vector<float> values;  // [N, kFootprintGrads]
};
void ProjectionBackward(const Splats& splats, const SplatCamera& camera, const FootprintGrads& grads, SplatGrads* out);

}  // namespace sparsenvs::splat_detail
