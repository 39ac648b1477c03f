// export --format 3dgs-ply (pipeline/stages/splat_ply.h): the workspace's splats as the standard PLY.
#include <cstdio>
#include <optional>

#include "io/check.h"
#include "io/workspace.h"
#include "pipeline/common/stage.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/stages/splat_fit.h"
#include "pipeline/stages/splat_ply.h"

namespace sparsenvs {
namespace fs = std::filesystem;

std::string ExportSplats(const std::string& workspace, const std::string& out_dir) {
  const Workspace ws(workspace);
  const fs::path source = ws.SplatsPath();
  if (!fs::exists(source))
    throw Error(Msg() << source.string() << ": no splats to export; run `sparsenvs finetune --workspace " << workspace << " --method splats` first");
  const Splats splats = GetSplatState(LoadCheckpoint(source), source.string()).splats;
  const std::optional<StageRecord> finetune = ws.ReadStage(StageName::kFinetune);
  if (!finetune || finetune->params.value("kept", "") != "splats")
    std::printf("export: notice: the finetune stage did not keep these splats (render uses the network); exporting them anyway\n");
  const fs::path out = out_dir.empty() ? ws.ExportDir("3dgs-ply") : fs::path(out_dir);
  StagedDirectory staged(out);
  WriteSplatPly(staged / "point_cloud.ply", splats);
  staged.Commit();
  std::printf("export: %zu splats\n", splats.size());
  return out.string();
}

}  // namespace sparsenvs
