#pragma once
// LLFF's poses_bounds.npy (N x 17 float64: a 3x5 [down right back | centre | H W focal] block
// flattened row-major, then near and far) and LLFF scene folders (poses_bounds.npy + images*/).
#include <filesystem>
#include <vector>

#include "io/image_io.h"
#include "io/npy.h"
#include "io/scene.h"

namespace sparsenvs {

struct LlffRow {
  Eigen::Matrix<double, 3, 5> block;
  double near = 0, far = 0;
};

// Throws sparsenvs::Error naming the file for a wrong shape or dtype, non-finite values,
// non-integer or non-positive H/W, non-positive focal, bounds that are not 0 < near < far, and
// 3x3 blocks that are not rotations.
std::vector<LlffRow> ReadPosesBounds(const std::filesystem::path& path);
std::vector<LlffRow> PosesBoundsFromNpy(const NpyArray& array, const std::string& origin);
NpyArray NpyFromPosesBounds(const std::vector<LlffRow>& rows);
void WritePosesBounds(const std::vector<LlffRow>& rows, const std::filesystem::path& path);  // atomic

// Row i of poses_bounds.npy is the i-th image in sorted file-name order (as imgs2poses writes it).
// `factor` 1 reads images/, otherwise images_<factor>/. The working camera is the row's camera
// scaled to the actual image size; source_camera keeps the row's H, W, focal. Test views are every
// 8th image (index % 8 == 0), LLFF's usual hold-out.
// `check` says how each image's size is read (ImageCheck in io/image_io.h), here and in the Blender and
// transforms.json loaders.
Scene LoadLlffScene(const std::filesystem::path& dir, int factor, ImageCheck check = ImageCheck::kDecode);
// The factor of the images folder an LLFF scene has: 1 for images/, N for images_N/; the largest N
// when there are several (the smallest images). Throws when there is none.
int DetectLlffFactor(const std::filesystem::path& dir);
// Rows from a scene, hwf from each view's source camera. Throws if a camera cannot be written in
// LLFF's model (fx != fy, off-centre principal point, distortion).
std::vector<LlffRow> PosesBoundsFromScene(const Scene& scene);

}  // namespace sparsenvs
