#pragma once
// COLMAP sparse models (cameras, images, points3D) in the .bin and .txt formats of COLMAP 3.8.
// The structs hold COLMAP's own fields (quaternion + translation, model id + params) so that
// read -> write reproduces a model exactly; conversion to the internal Camera/Rigid3 is separate.
#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "io/camera.h"

namespace sparsenvs {

constexpr uint64_t kInvalidPoint3DId = std::numeric_limits<uint64_t>::max();

struct ColmapCamera {
  uint32_t camera_id = 0;
  int model_id = 0;  // SIMPLE_PINHOLE 0, PINHOLE 1, SIMPLE_RADIAL 2, RADIAL 3, OPENCV 4, ...
  uint64_t width = 0, height = 0;
  std::vector<double> params;
};

struct ColmapImage {
  uint32_t image_id = 0;
  Eigen::Vector4d qvec{1, 0, 0, 0};  // cam_from_world rotation, (w, x, y, z)
  Eigen::Vector3d tvec = Eigen::Vector3d::Zero();
  uint32_t camera_id = 0;
  std::string name;
  std::vector<Eigen::Vector2d> points2d;
  std::vector<uint64_t> point3d_ids;  // kInvalidPoint3DId where a keypoint has no 3-D point
};

struct ColmapTrackElement {
  uint32_t image_id = 0;
  uint32_t point2d_idx = 0;
};

struct ColmapPoint3D {
  uint64_t point3d_id = 0;
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
  std::array<uint8_t, 3> rgb{0, 0, 0};
  double error = 0;
  std::vector<ColmapTrackElement> track;
};

struct ColmapModel {
  std::map<uint32_t, ColmapCamera> cameras;
  std::map<uint32_t, ColmapImage> images;
  std::map<uint64_t, ColmapPoint3D> points3d;
};

// Model names and parameter counts of COLMAP's camera models.
const char* ColmapModelName(int model_id);  // nullptr for an unknown id
int ColmapModelId(const std::string& name);  // -1 for an unknown name
int ColmapModelNumParams(int model_id);      // -1 for an unknown id

// Reads dir/{cameras,images,points3D}.bin, or the .txt files when no .bin exist.
// Throws sparsenvs::Error naming the file on missing files, truncation, unknown camera models,
// wrong parameter counts, NaN/Inf values, dangling ids and trailing garbage.
ColmapModel ReadColmapModel(const std::filesystem::path& dir);
ColmapModel ReadColmapModelBinary(const std::filesystem::path& dir);
ColmapModel ReadColmapModelText(const std::filesystem::path& dir);
// Each file is written atomically; doubles in text use 17 significant digits (exact round trip).
void WriteColmapModelBinary(const ColmapModel& model, const std::filesystem::path& dir);
void WriteColmapModelText(const ColmapModel& model, const std::filesystem::path& dir);

// Internal camera <-> COLMAP camera. Supported: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL,
// OPENCV; others throw. ToColmap picks the simplest model that holds the camera exactly.
Camera CameraFromColmap(const ColmapCamera& camera);
ColmapCamera ColmapFromCamera(const Camera& camera, uint32_t camera_id);

}  // namespace sparsenvs
