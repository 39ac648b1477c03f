// The camera files `render --cameras` and `import-transforms` read: an instant-ngp / nerfstudio
// transforms.json, a nerfstudio camera_path.json or a cameras.json (one reader tells them apart).
#include "io/transforms_json.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(camera_file) {
  using namespace sparsenvs;
  const auto path = fuzz::WriteInput("transforms.json", data, size);
  fuzz::Parse([&] { ReadCameraFile(path); });
  fuzz::Parse([&] { LoadTransformsScene(path, ImageCheck::kHeader); });
  // as import-transforms reads it: fisheye frames read for undistortion
  fuzz::Parse([&] { LoadTransformsScene(path, ImageCheck::kHeader, MissingImages::kSkip, FisheyeLens::kUndistort); });
}
