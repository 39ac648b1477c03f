// The camera files `render --cameras` and `import-transforms` read: an instant-ngp / nerfstudio
// transforms.json, a nerfstudio camera_path.json or a cameras.json (one reader tells them apart).
// An 8 x 6 PNG lies at images/a.png beside the input, so that frames which name it get as far as
// their camera (intrinsics, distortion, the fisheye's terms, the size check).
#include <fstream>

#include "io/transforms_json.h"
#include "tests/fuzz/fuzz_target.h"

namespace {
constexpr unsigned char kPng[] = {
    0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 0x00, 0x00, 0x00, 0x0d, 0x49, 0x48, 0x44, 0x52, 0x00, 0x00, 0x00, 0x08, 0x00,
    0x00, 0x00, 0x06, 0x08, 0x02, 0x00, 0x00, 0x00, 0x71, 0x67, 0x48, 0xac, 0x00, 0x00, 0x00, 0x11, 0x49, 0x44, 0x41, 0x54, 0x78,
    0xda, 0x63, 0xd0, 0x08, 0xa8, 0xc0, 0x8a, 0x18, 0x06, 0x52, 0x02, 0x00, 0x21, 0x59, 0x2d, 0x01, 0x14, 0x70, 0x68, 0x32, 0x00,
    0x00, 0x00, 0x00, 0x49, 0x45, 0x4e, 0x44, 0xae, 0x42, 0x60, 0x82};
}  // namespace

SPARSENVS_FUZZ_TARGET(camera_file) {
  using namespace sparsenvs;
  const auto path = fuzz::WriteInput("transforms.json", data, size);
  std::filesystem::create_directories(path.parent_path() / "images");
  std::ofstream(path.parent_path() / "images/a.png", std::ios::binary).write(reinterpret_cast<const char*>(kPng), sizeof kPng);
  fuzz::Parse([&] { ReadCameraFile(path); });
  fuzz::Parse([&] { LoadTransformsScene(path, ImageCheck::kHeader); });
  // as import-transforms reads it: fisheye frames read for undistortion
  fuzz::Parse([&] { LoadTransformsScene(path, ImageCheck::kHeader, MissingImages::kSkip, FisheyeLens::kUndistort); });
}
