// The EXIF block of a photo (exiv2 reads it, io/exif.cc interprets it) and the focal prior taken
// from it.
#include "io/exif.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(exif) {
  using namespace sparsenvs;
  fuzz::Parse([&] {
    const ExifInfo exif = ReadExif(fuzz::WriteInput("photo.jpg", data, size));
    FocalFromExif(exif, 4032, 3024);
    if (exif.pixel_width && exif.pixel_height) FocalFromExif(exif, *exif.pixel_width, *exif.pixel_height);
  });
}
