// A workspace's scene/cameras.json.
#include "io/scene.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(cameras_json) {
  using namespace sparsenvs;
  fuzz::Parse([&] { ReadSceneJson(fuzz::WriteInput("cameras.json", data, size)); });
}
