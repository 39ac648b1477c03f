#pragma once
// An HTML page that shows splats interactively in the browser, offline: the Gaussians embedded in
// the page, drawn by our own WebGL2 code (each Gaussian's 2-D footprint from its covariance and its
// colour with the degree-1 view dependence, as the rasteriser of model/splats.h computes them, sorted
// back to front, alpha-blended). Drag to orbit,
// wheel to zoom, right-drag to pan; the page opens at a source camera's pose.
#include <filesystem>

#include "io/camera.h"
#include "model/splats.h"

namespace sparsenvs {

// The most Gaussians a page holds: the most opaque, when there are more (16 floats each: the page stays under ~13 MB).
inline constexpr size_t kViewerMaxSplats = 150000;

// Writes the page (atomically). `camera` / `cam_from_world`: the view it opens at; `target`: the
// point it orbits about.
void WriteSplatViewer(const std::filesystem::path& path, const Splats& splats, const Camera& camera, const Rigid3& cam_from_world,
                      const Eigen::Vector3d& target, const std::string& title);

}  // namespace sparsenvs
