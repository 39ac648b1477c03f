// A workspace's manifest.json and the stage records in it, read as the stages read them.
#include "io/atomic_file.h"
#include "io/workspace.h"
#include "pipeline/common/stage_record.h"
#include "pipeline/sfm/sfm.h"
#include "tests/fuzz/fuzz_target.h"

SPARSENVS_FUZZ_TARGET(manifest) {
  using namespace sparsenvs;
  const auto root = fuzz::FreshScratch() / "ws";
  const Workspace ws(root);
  WriteFileAtomic(ws.ManifestPath(), std::string(reinterpret_cast<const char*>(data), size));
  fuzz::Parse([&] {
    ws.ReadManifest();
    for (const char* stage : {StageName::kSfm, StageName::kImport, StageName::kInfer, StageName::kRender})
      if (const auto record = ws.ReadStage(stage)) ReadRecord<SfmRecord>(record->params);
    ws.HasScene();
  });
}
