// A COLMAP model, binary and text: the first byte picks which of its three files the rest of the
// input replaces (cameras, images, points3D) and in which form; the other two are a small valid
// model's, so that the references between the files are followed.
#include <string>

#include "io/atomic_file.h"
#include "io/colmap_model.h"
#include "tests/fuzz/fuzz_target.h"

namespace {

sparsenvs::ColmapModel SmallModel() {
  using namespace sparsenvs;
  ColmapModel m;
  m.cameras[1] = ColmapCamera{1, 2, 64, 48, {50, 32, 24, 0.01}};
  ColmapImage image;
  image.image_id = 1, image.camera_id = 1, image.name = "a.jpg";
  image.points2d = {{10, 12}, {20, 22}};
  image.point3d_ids = {7, kInvalidPoint3DId};
  m.images[1] = image;
  ColmapPoint3D point;
  point.point3d_id = 7, point.xyz = {0.5, 0.25, 3}, point.rgb = {10, 20, 30}, point.error = 0.5;
  point.track = {{1, 0}};
  m.points3d[7] = point;
  return m;
}

}  // namespace

SPARSENVS_FUZZ_TARGET(colmap_model) {
  using namespace sparsenvs;
  if (size < 1) return;
  const bool text = data[0] & 4;
  const char* const names[2][3] = {{"cameras.bin", "images.bin", "points3D.bin"}, {"cameras.txt", "images.txt", "points3D.txt"}};
  const auto dir = fuzz::FreshScratch() / "sparse";
  if (text) WriteColmapModelText(SmallModel(), dir);
  else WriteColmapModelBinary(SmallModel(), dir);
  WriteFileAtomic(dir / names[text][data[0] % 3], std::string(reinterpret_cast<const char*>(data + 1), size - 1));
  fuzz::Parse([&] {
    const ColmapModel model = ReadColmapModel(dir);
    for (const auto& [id, camera] : model.cameras) CameraFromColmap(camera);
  });
}
