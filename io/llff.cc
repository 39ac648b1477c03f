#include "io/llff.h"

#include <algorithm>
#include <cmath>

#include "io/check.h"
#include "io/image_io.h"

namespace sparsenvs {
namespace fs = std::filesystem;

std::vector<LlffRow> PosesBoundsFromNpy(const NpyArray& array, const std::string& origin) {
  if (array.shape.size() != 2 || array.shape[1] != 17 || array.shape[0] < 1) {
    std::string shape;
    for (auto d : array.shape) shape += (shape.empty() ? "" : ", ") + std::to_string(d);
    throw Error(Msg() << origin << ": poses_bounds must have shape (N, 17), found (" << shape << ")");
  }
  std::vector<LlffRow> rows(array.shape[0]);
  for (int64_t i = 0; i < array.shape[0]; ++i) {
    LlffRow& row = rows[i];
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 5; ++c) row.block(r, c) = array.at(i, r * 5 + c);
    row.near = array.at(i, 15);
    row.far = array.at(i, 16);
    const std::string where = origin + ": row " + std::to_string(i);
    if (!row.block.allFinite() || !std::isfinite(row.near) || !std::isfinite(row.far))
      throw Error(Msg() << where << " has NaN or Inf values");
    const double h = row.block(0, 4), w = row.block(1, 4), f = row.block(2, 4);
    if (h < 1 || w < 1 || h != std::floor(h) || w != std::floor(w) || h > 1e6 || w > 1e6)
      throw Error(Msg() << where << ": image size H=" << h << " W=" << w << " is not a positive integer");
    if (f <= 0) throw Error(Msg() << where << ": focal " << f << " is not positive");
    if (!(row.near > 0 && row.far > row.near))
      throw Error(Msg() << where << ": bounds near=" << row.near << " far=" << row.far << " are not 0 < near < far");
    const Eigen::Matrix3d axes = row.block.leftCols<3>();
    const double error = (axes.transpose() * axes - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    if (error > 1e-4) throw Error(Msg() << where << ": the 3x3 axes are not orthonormal (error " << error << ")");
    // [down, right, back] is a right-handed frame exactly when (right, down, forward) is.
    Camera camera;
    Rigid3 pose;
    CameraFromLlff(row.block, &camera, &pose);
    if (pose.rotation.determinant() < 0) throw Error(Msg() << where << ": the camera axes form a reflection, not a rotation");
  }
  return rows;
}

std::vector<LlffRow> ReadPosesBounds(const fs::path& path) { return PosesBoundsFromNpy(ReadNpy(path), path.string()); }

NpyArray NpyFromPosesBounds(const std::vector<LlffRow>& rows) {
  NpyArray array;
  array.dtype = NpyDtype::kFloat64;
  array.shape = {static_cast<int64_t>(rows.size()), 17};
  array.data.reserve(rows.size() * 17);
  for (const LlffRow& row : rows) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 5; ++c) array.data.push_back(row.block(r, c));
    array.data.push_back(row.near);
    array.data.push_back(row.far);
  }
  return array;
}

void WritePosesBounds(const std::vector<LlffRow>& rows, const fs::path& path) { WriteNpy(path, NpyFromPosesBounds(rows)); }

int DetectLlffFactor(const fs::path& dir) {
  int best = 0;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    if (!entry.is_directory()) continue;
    const std::string name = entry.path().filename().string();
    if (name == "images") best = std::max(best, 1);
    if (name.rfind("images_", 0) == 0 && name.size() > 7 && name.find_first_not_of("0123456789", 7) == std::string::npos)
      best = std::max(best, std::stoi(name.substr(7)));
  }
  if (best == 0) throw Error(Msg() << dir.string() << ": LLFF scene has no images/ or images_<N>/ folder");
  return best;
}

Scene LoadLlffScene(const fs::path& dir, int factor, ImageCheck check) {
  if (factor < 1) throw Error(Msg() << dir.string() << ": factor must be >= 1, got " << factor);
  const fs::path poses_path = dir / "poses_bounds.npy";
  if (!fs::exists(poses_path)) throw Error(Msg() << dir.string() << ": not an LLFF scene (no poses_bounds.npy)");
  const std::vector<LlffRow> rows = ReadPosesBounds(poses_path);
  const fs::path images_dir = dir / (factor == 1 ? "images" : "images_" + std::to_string(factor));
  if (!fs::is_directory(images_dir))
    throw Error(Msg() << images_dir.string() << ": missing; this LLFF scene has no images for --factor " << factor);
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(images_dir))
    if (entry.is_regular_file() && IsImageFileName(entry.path())) files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  if (files.size() != rows.size())
    throw Error(Msg() << images_dir.string() << ": holds " << files.size() << " images but poses_bounds.npy has " << rows.size() << " rows");

  Scene scene;
  for (size_t i = 0; i < rows.size(); ++i) {
    SceneView view;
    view.name = files[i].filename().string();
    view.source_image = files[i];
    view.split = i % 8 == 0 ? "test" : "train";
    CameraFromLlff(rows[i].block, &view.source_camera, &view.cam_from_world);
    const cv::Size size = ReadImageSize(files[i], check);
    // One image size, with the aspect ratio of poses_bounds.npy's H x W (LLFF stacks the images).
    if (i > 0 && size != cv::Size(scene.views[0].camera.width, scene.views[0].camera.height))
      throw Error(Msg() << files[i].string() << ": is " << size.width << "x" << size.height << " but " << files[0].filename().string() << " is "
                        << scene.views[0].camera.width << "x" << scene.views[0].camera.height << "; an LLFF scene has one image size");
    if (std::abs(static_cast<double>(size.width) / size.height - static_cast<double>(view.source_camera.width) / view.source_camera.height) > 0.01 * size.width / size.height)
      throw Error(Msg() << files[i].string() << ": is " << size.width << "x" << size.height << ", not of the " << view.source_camera.width << "x"
                        << view.source_camera.height << " aspect poses_bounds.npy gives");
    view.camera = view.source_camera.Scaled(size.width, size.height);
    view.near = rows[i].near;
    view.far = rows[i].far;
    scene.views.push_back(view);
  }
  scene.kind = ClassifySceneKind(scene.views);
  ValidateScene(scene, dir.string());
  return scene;
}

std::vector<LlffRow> PosesBoundsFromScene(const Scene& scene) {
  // LLFF rows follow the sorted image file names.
  std::vector<const SceneView*> sorted;
  for (const SceneView& view : scene.views) sorted.push_back(&view);
  std::sort(sorted.begin(), sorted.end(), [](const SceneView* a, const SceneView* b) { return a->name < b->name; });
  std::vector<LlffRow> rows;
  for (const SceneView* view_ptr : sorted) {
    const SceneView& view = *view_ptr;
    if (!IsLlffRepresentable(view.source_camera))
      throw Error(Msg() << view.name << ": camera has fx != fy, an off-centre principal point or distortion, which "
                        << "poses_bounds.npy cannot hold; export to colmap-txt or transforms instead");
    rows.push_back({LlffFromCamera(view.source_camera, view.cam_from_world), view.near, view.far});
  }
  return rows;
}

}  // namespace sparsenvs
