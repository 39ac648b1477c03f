#pragma once
// Depth maps and point clouds as files other tools open: 16-bit PNG (a stated unit per count), NumPy
// .npy and PFM (float32), and binary PLY point clouds with colours (MeshLab, CloudCompare, Open3D).
#include <filesystem>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace sparsenvs {

// depth: CV_32F. Every write is atomic.
// png16: round(depth / units_per_count), clamped to 0..65535 (0 also for NaN or negative depths).
void WriteDepthPng16(const std::filesystem::path& path, const cv::Mat& depth, double units_per_count);
// npy: float32, shape (H, W), C order.
void WriteDepthNpy(const std::filesystem::path& path, const cv::Mat& depth);
// PFM: "Pf" (one channel), little-endian (scale -1), rows stored bottom to top as the format has them.
void WriteDepthPfm(const std::filesystem::path& path, const cv::Mat& depth);
// Reads any of the three back as CV_32F (png16 times units_per_count); throws sparsenvs::Error
// naming the file for anything else.
cv::Mat ReadDepthFile(const std::filesystem::path& path, double units_per_count = 1);

struct PointCloud {
  std::vector<Eigen::Vector3f> points;
  std::vector<Eigen::Matrix<uint8_t, 3, 1>> colours;  // RGB
};
// Binary little-endian PLY: vertex x, y, z (float), red, green, blue (uchar).
void WritePly(const std::filesystem::path& path, const PointCloud& cloud);
// Reads what WritePly writes (and other binary little-endian or ASCII PLYs with those properties
// first); throws naming the file for a malformed one.
PointCloud ReadPly(const std::filesystem::path& path);

}  // namespace sparsenvs
