// A photo's size: our own PNG header read (ImageCheck::kHeader), then the decoder's.
#include "io/image_io.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(image_header) {
  using namespace sparsenvs;
  const auto path = fuzz::WriteInput("image.png", data, size);
  fuzz::Parse([&] { ReadImageSize(path, ImageCheck::kHeader); });
  fuzz::Parse([&] { ReadImageSize(path, ImageCheck::kDecode); });
}
