#pragma once
// The standard 3D Gaussian splatting PLY (binary little-endian): per Gaussian x y z, nx ny nz (0),
// f_dc_0..2, f_rest_* (channel-major: every coefficient of red, then green, then blue), opacity as
// a logit, scale_0..2 as logs, rot_0..3 as (w, x, y, z) — what the reference implementation writes
// and common splat viewers open.
#include <filesystem>
#include <string>
#include <vector>

#include "model/splats.h"

namespace sparsenvs {

// The property names in file order, for Splats' degree (kSplatShCoefficients).
std::vector<std::string> SplatPlyProperties();
void WriteSplatPly(const std::filesystem::path& path, const Splats& splats);  // atomic
// Reads a file WriteSplatPly wrote, or any 3DGS PLY with these properties in this order (a higher SH
// degree's extra f_rest_* are dropped). A file that is not one gets an Error naming it and the problem.
Splats ReadSplatPly(const std::filesystem::path& path);

// export --format 3dgs-ply (pipeline/stages/splat_export.cc; the rest of this header needs no
// LibTorch and builds in the fuzz harnesses): the workspace's splats (ws/model/splats/latest.ckpt) as
// <out>/point_cloud.ply (default out: <workspace>/export/3dgs-ply), in the workspace's frame (that of
// export --format colmap-txt / transforms). Returns the folder written.
std::string ExportSplats(const std::string& workspace, const std::string& out);

}  // namespace sparsenvs
