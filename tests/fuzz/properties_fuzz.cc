// A furniture catalogue's Java .properties text (ISO-8859-1, \uXXXX escapes, continuations).
#include "pipeline/datagen/furniture.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(properties) {
  using namespace sparsenvs;
  fuzz::Parse([&] { ParseProperties(std::string(reinterpret_cast<const char*>(data), size)); });
}
