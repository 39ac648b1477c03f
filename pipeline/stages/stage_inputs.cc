#include "pipeline/stages/stage_inputs.h"

#include "pipeline/stages/finetune.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>

#include "io/check.h"
#include "io/digest.h"
#include "io/json_file.h"
#include "io/scene.h"
#include "pipeline/common/stage.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

bool Interactive() { return isatty(fileno(stdout)); }

}  // namespace

TrainingScene WorkspaceScene(const Workspace& ws, int resolution, const std::vector<int>* only) {
  ws.RequireScene();
  Scene scene = ReadSceneJson(ws.CamerasPath());
  if (only) {
    std::vector<SceneView> kept;
    for (int i : *only) kept.push_back(scene.views.at(i));
    scene.views = std::move(kept);
  }
  for (SceneView& v : scene.views) v.source_image = ws.ImagePath(v.name);
  return MakeTrainingScene(scene, ws.root().filename().string(), resolution);
}

std::vector<int> ViewsOfSplit(const TrainingScene& scene, const std::string& split) {
  std::vector<int> out;
  for (size_t i = 0; i < scene.views.size(); ++i)
    if (scene.views[i].split == split) out.push_back(static_cast<int>(i));
  return out;
}

std::string InferWeights(const InferRecord& infer) {
  return LocateWeights(infer.weights_path.empty() ? infer.checkpoint : infer.weights_path);
}

Weights ActiveWeights(const Workspace& ws, const std::string& needed_by) {
  const InferRecord infer = RequireInfer(ws, needed_by);
  Weights w;
  const std::optional<StageRecord> finetune = ws.ReadStage(StageName::kFinetune);
  const fs::path tuned = ws.FinetunedWeightsPath();
  // A fine-tune whose held-out check kept the base weights hands on the base weights; so does a
  // fit of splats (whatever its check said: its network is infer's).
  const bool kept_base = finetune && ((finetune->params.contains("kept") && finetune->params["kept"] == "base") ||
                                      finetune->params.value("method", "network") == "splats");
  if (finetune && finetune->status == "done" && fs::exists(tuned) && !kept_base) {
    w.path = tuned.string();
    w.finetuned = true;
    w.finetune_steps = ReadRecord<FinetuneRecord>(finetune->params, ws.ManifestPath().string() + ": finetune").steps;
  } else {
    w.path = InferWeights(infer);
  }
  if (!fs::exists(w.path)) throw Error(Msg() << w.path << ": weights not found (recorded by the infer stage); rerun `sparsenvs infer`");
  w.digest = DigestFile(w.path);
  return w;
}

std::optional<std::string> ActiveSplats(const Workspace& ws) {
  const std::optional<StageRecord> finetune = ws.ReadStage(StageName::kFinetune);
  if (!finetune || finetune->status != "done" || finetune->params.value("method", "network") != "splats" ||
      finetune->params.value("kept", "") != "splats")
    return std::nullopt;
  if (!fs::exists(ws.SplatsPath()))
    throw Error(Msg() << ws.SplatsPath().string() << ": the splats the finetune stage kept are gone; rerun `sparsenvs finetune --method splats`");
  return ws.SplatsPath().string();
}

std::string RenderSourceDigest(const Workspace& ws) {
  const std::optional<std::string> splats = ActiveSplats(ws);
  return splats ? DigestFile(*splats) : ActiveWeights(ws, StageName::kRender).digest;
}

std::map<int, torch::Tensor> EncodeWorkspaceSources(Network& network, const Workspace& ws, const TrainingScene& scene,
                                                    const std::vector<int>& sources, double feature_scale, const std::string& feature_source,
                                                    bool mirrored) {
  auto encode = [&](const TrainingView& v, double scale) { return EncodeView(network, mirrored ? MirroredView(v) : v, scale); };
  std::optional<TrainingScene> detail;  // the sources' photos only, detail->views[k] for sources[k]
  if (feature_scale > 1 && feature_source == "photos")
    detail = WorkspaceScene(ws, static_cast<int>(std::lround(std::max(scene.width(), scene.height()) * feature_scale)), &sources);
  std::map<int, torch::Tensor> out;
  for (size_t k = 0; k < sources.size(); ++k) {
    const int i = sources[k];
    if (!detail) {
      out[i] = encode(scene.views[i], feature_scale);
      continue;
    }
    const TrainingView& v = detail->views[k];
    out[i] = encode(v, std::lround(scene.views[i].camera.width * feature_scale) / static_cast<double>(v.camera.width));
  }
  return out;
}

std::string Stem(const std::string& name) { return fs::path(name).stem().string(); }

std::function<void(double)> Progress(const std::string& label) {
  auto last = std::make_shared<int>(-1);
  return [label, last](double fraction) {
    if (Interactive()) {
      const int width = 30, filled = static_cast<int>(fraction * width);
      std::printf("\r%s [%s%s] %3.0f%%", label.c_str(), std::string(filled, '#').c_str(), std::string(width - filled, ' ').c_str(),
                  100 * fraction);
      if (fraction >= 1) std::printf("\r%s\r", std::string(label.size() + width + 8, ' ').c_str());
    } else if (static_cast<int>(fraction * 4) > *last) {
      *last = static_cast<int>(fraction * 4);
      std::printf("%s %3.0f%%\n", label.c_str(), 100 * fraction);
    }
    std::fflush(stdout);
  };
}

}  // namespace sparsenvs
