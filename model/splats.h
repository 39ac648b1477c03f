#pragma once
// A scene as 3D Gaussians ("splats") and a differentiable CPU rasteriser of them: each Gaussian
// projected to a 2-D conic, binned into 16x16 tiles, depth-ordered, and alpha-composited front to
// back with early stop; the backward pass walks each pixel's Gaussians back to front. Forward and
// backward are written on 16-float vectors (one tile row at a time) in one copy per instruction set,
// as the fused kernels are, and run over tiles on every core. No LibTorch autograd: the gradients are
// derived here and checked against fp64 finite differences (tests/model/splats_test.cc).
//
// Conventions: OpenCV camera axes (x right, y down, z forward), pixel centres at +0.5, as io/camera.h.
// A Gaussian's colour is degree-1 spherical harmonics of the direction from the camera centre to it,
// with 3D Gaussian splatting's constants and its +0.5 offset, clamped below at 0; its opacity is the
// sigmoid of a logit; its covariance R(q) diag(e^s)^2 R(q)^T, q a quaternion (w, x, y, z) that need
// not be normalised. The 2-D covariance is dilated by 0.3 px^2 (as 3D Gaussian splatting does), so
// that a Gaussian smaller than a pixel still covers one.
#include <array>
#include <cstdint>
#include <vector>

#include "model/isa.h"  // FusionIsa

namespace sparsenvs {

inline constexpr int kSplatShCoefficients = 4;  // degree 1: a constant and three linear terms per channel
inline constexpr int kSplatTile = 16;

// N Gaussians, structure of arrays; every array holds size() entries of its width.
struct Splats {
  std::vector<float> position;   // [N,3] world
  std::vector<float> log_scale;  // [N,3] log of the standard deviations along the Gaussian's axes
  std::vector<float> rotation;   // [N,4] quaternion (w, x, y, z)
  std::vector<float> opacity;    // [N] logit
  std::vector<float> sh;         // [N,3,4] per channel: the constant, then the coefficients of -y, z, -x
  size_t size() const { return opacity.size(); }
  void Resize(size_t n);
  // Throws std::invalid_argument naming the array whose length disagrees with the opacity's.
  void CheckShapes() const;
  bool AllFinite() const;
};

// The same arrays as gradients (or Adam moments) of a Splats of the same size.
using SplatGrads = Splats;

// Pinhole camera and pose: x_cam = rotation (x_world - centre), rotation row-major.
struct SplatCamera {
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::array<double, 9> rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};
  std::array<double, 3> centre{0, 0, 0};
  double near = 0.01;  // Gaussians with a camera depth below this are not drawn
};

struct SplatImage {
  int width = 0, height = 0;
  std::vector<float> rgb;    // [3,H,W] planar
  std::vector<float> depth;  // [H,W] sum of weight x camera depth (divide by alpha for the expected depth)
  std::vector<float> alpha;  // [H,W] 1 - final transmittance
};

// A Gaussian seen by the camera: its 2-D footprint and what the compositing needs.
struct ProjectedSplats {
  std::vector<float> u, v;             // centre in pixels
  std::vector<float> conic_a, conic_b, conic_c;  // inverse 2-D covariance [[a, b], [b, c]]
  std::vector<float> opacity;          // sigmoid of the logit
  std::vector<float> depth;            // camera z
  std::vector<float> r, g, b;          // colour (after the clamp)
  std::vector<uint8_t> clamped;        // per channel bit: the colour was clamped at 0
  std::vector<float> ext_x, ext_y;     // half-extent in pixels of the region where alpha >= kSplatMinAlpha
  std::vector<int> rect;               // [N,4] tiles x0, y0, x1, y1 (exclusive); empty rect: not drawn
};

// What the backward pass needs from its forward pass.
struct RasterState {
  SplatCamera camera;
  std::array<float, 3> background{0, 0, 0};
  ProjectedSplats projected;
  int tiles_x = 0, tiles_y = 0;
  std::vector<int64_t> tile_begin;  // [tiles + 1] offsets into tile_splats
  std::vector<int> tile_splats;     // per tile, the Gaussians in front-to-back order
  std::vector<int> last;            // [H,W] count of the tile's list entries each pixel went through
  std::vector<float> transmittance; // [H,W] final
};

// Stops a pixel before the Gaussian that would take its transmittance below this.
inline constexpr float kSplatMinTransmittance = 1e-4f;
// A Gaussian's alpha at a pixel: min(kSplatMaxAlpha, opacity e^power); below kSplatMinAlpha it is skipped.
inline constexpr float kSplatMaxAlpha = 0.99f;
inline constexpr float kSplatMinAlpha = 1.0f / 255.0f;

// Renders the Gaussians; `state`, if given, keeps what RasterizeBackward needs.
SplatImage Rasterize(const Splats& splats, const SplatCamera& camera, const std::array<float, 3>& background,
                     RasterState* state = nullptr, FusionIsa isa = BestFusionIsa());

// Adds to `grads` (resized and zeroed if its size differs) the gradients of a loss with respect to
// every parameter, given its gradients with respect to the image's rgb [3,H,W] and depth [H,W] (either
// may be empty: zero). `grad_mean2d`, if given, receives each Gaussian's |dL/d(u,v)| summed over calls
// (the densification statistic of 3D Gaussian splatting).
void RasterizeBackward(const Splats& splats, const RasterState& state, const std::vector<float>& grad_rgb,
                       const std::vector<float>& grad_depth, SplatGrads* grads, std::vector<float>* grad_mean2d = nullptr,
                       FusionIsa isa = BestFusionIsa());

// Gaussian i's rotation, that of its quaternion normalised (the identity for a zero quaternion), and
// its 3-D covariance R diag(e^s)^2 R^T; both row-major.
std::array<double, 9> SplatRotation(const Splats& splats, size_t i);
std::array<double, 9> SplatCovariance(const Splats& splats, size_t i);

// The projection alone (Rasterize's first step), for tests and for counting visible Gaussians.
ProjectedSplats ProjectSplats(const Splats& splats, const SplatCamera& camera);

// 3D Gaussian splatting's spherical-harmonics constants (degree 0 and 1).
inline constexpr float kShC0 = 0.28209479177387814f;
inline constexpr float kShC1 = 0.4886025119029199f;

}  // namespace sparsenvs
