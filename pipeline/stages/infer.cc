#include "pipeline/stages/infer.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "io/check.h"
#include "io/digest.h"
#include "pipeline/common/stage.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/render/checkpoint.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

void InferOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (checkpoint.empty()) throw Error("missing --checkpoint");
  if (resolution < 32) throw Error("--resolution must be at least 32");
  if (!(feature_scale > 0 && feature_scale <= 4)) throw Error("--feature-scale must be in (0, 4]");
  if (feature_source != "photos" && feature_source != "working")
    throw Error(Msg() << "--feature-source must be photos or working, not '" << feature_source << "'");
}

void CheckResolutionWithin(int resolution, int longest_side, const fs::path& image) {
  if (resolution > longest_side)
    throw Error(Msg() << image.string() << ": --resolution " << resolution << " is above the photos' own size (longest side " << longest_side
                      << " px); give at most " << longest_side << " (the network cannot add detail the photos do not have)");
}

InferRecord RequireInfer(const Workspace& ws, const std::string& needed_by) {
  return ReadRecord<InferRecord>(RequireStage(ws, StageName::kInfer, needed_by).params, ws.ManifestPath().string() + ": infer");
}

void Infer(const InferOptions& o) {
  const StageStart start(o.workspace);
  const Workspace& ws = start.ws;
  const std::string weights = LocateWeights(o.checkpoint);
  if (!fs::exists(weights)) throw Error(Msg() << o.checkpoint << ": weights not found");
  const Checkpoint checkpoint = LoadCheckpoint(weights);
  Network network = NetworkFromCheckpoint(checkpoint, weights);
  network->eval();
  const TrainingScene scene = WorkspaceScene(ws, o.resolution);
  if (o.resolution_given && !scene.views.empty())
    CheckResolutionWithin(o.resolution, std::max(scene.width(), scene.height()), ws.ImagePath(scene.views.front().name));
  const std::vector<int> sources = ViewsOfSplit(scene, "train");
  if (sources.size() < 2)
    throw Error(Msg() << ws.CamerasPath().string() << ": has " << sources.size() << " source view; infer needs at least 2");
  const std::string digest = DigestFile(weights);
  Checkpoint features;
  features.config = checkpoint.config;
  std::printf("infer: encoding %zu source views (%dx%d, feature scale %g)\n", sources.size(), scene.width(), scene.height(), o.feature_scale);
  std::fflush(stdout);
  for (const auto& [i, map] : EncodeWorkspaceSources(network, ws, scene, sources, o.feature_scale, o.feature_source))
    features.tensors["features/" + scene.views[i].name] = map;
  InferRecord record = InferRecord::Of(o);
  features.meta = RecordParams(record);
  features.meta["weights_digest"] = digest;
  features.meta["size"] = {scene.width(), scene.height()};
  fs::create_directories(ws.ModelDir());
  SaveCheckpoint(features, ws.FeaturesPath());
  // The path as given is the option `run` compares; later stages load the weights from weights_path.
  record.weights_path = weights;
  ws.WriteStage(StageName::kInfer, DoneRecord(ws, RecordParams(record), {{o.checkpoint, digest}}, {ws.FeaturesPath()}, start.timer));
  const torch::Tensor& first = features.tensors.begin()->second;
  std::printf("infer: %zu source feature maps of %lldx%lld (images %dx%d, feature scale %g from the %s images) from %s (%s) -> %s\n",
              sources.size(), static_cast<long long>(first.size(2)), static_cast<long long>(first.size(1)), scene.width(), scene.height(),
              o.feature_scale, o.feature_scale > 1 && o.feature_source == "photos" ? "photos'" : "working", weights.c_str(),
              WeightsProvenance(checkpoint).c_str(), ws.Relative(ws.FeaturesPath()).c_str());
}

}  // namespace sparsenvs
