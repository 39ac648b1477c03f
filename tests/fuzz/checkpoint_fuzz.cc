// A checkpoint (`train` writes them; `infer`, `finetune`, `eval` and `model-info` read them): the
// header checked against the file before anything is sized from it, and the provenance its meta gives.
#include <string_view>

#include "pipeline/render/checkpoint_file.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(checkpoint) {
  using namespace sparsenvs;
  fuzz::Parse([&] {
    const CheckpointLayout layout = ReadCheckpointLayout(std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.ckpt");
    WeightsProvenance(layout.meta);
    PriorLegs(layout.meta, "fuzz.ckpt");
  });
}
