// A Sweet Home 3D furniture archive (.sh3f, a zip): its catalogue, then each of its first models'
// OBJ, materials and textures.
#include "pipeline/datagen/furniture.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(furniture_archive) {
  using namespace sparsenvs;
  fuzz::Parse([&] {
    const auto models = ReadFurnitureCatalogues(fuzz::WriteInput("catalogue.sh3f", data, size));
    for (size_t i = 0; i < models.size() && i < 2; ++i) fuzz::Parse([&] { LoadFurnitureModel(models[i]); });
  });
}
