#pragma once
// Export the workspace's cameras for other tools: COLMAP (GUI, model_analyzer), LLFF loaders,
// instant-ngp and nerfstudio.
#include <string>

namespace sparsenvs {

struct ExportOptions {
  std::string workspace;
  std::string format;  // colmap-txt | colmap-bin | llff | transforms (3dgs-ply: ExportSplats, pipeline/stages/splat_ply.h)
  std::string out;     // default: <workspace>/export/<format>
  void Check() const;  // throws sparsenvs::Error
};

// colmap-*: cameras/images/points3D for the images in <workspace>/images (one shared camera when
//           all views have the same intrinsics) and an empty points3D.
// llff:     poses_bounds.npy and the images in images_<k>/ (k = source width / width), as LLFF's
//           loaders expect.
// transforms: transforms.json with per-frame intrinsics and paths relative to it.
// Returns the folder written.
std::string Export(const ExportOptions& options);

}  // namespace sparsenvs
