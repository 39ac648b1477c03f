#pragma once
// What the stages after normalize read from the workspace: its scene at the working resolution, the
// weights in use, the sources' feature maps, and a progress display.
#include <Eigen/Core>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "io/workspace.h"
#include "model/network.h"
#include "pipeline/sfm/normalize.h"
#include "pipeline/stages/infer.h"
#include "pipeline/render/training_data.h"

namespace sparsenvs {

// The workspace's scene at the network's working resolution (undistorted, longest side `resolution`);
// with `only`, just those views (indices into the full list, in that order), so that no other photo
// is decoded.
TrainingScene WorkspaceScene(const Workspace& ws, int resolution, const std::vector<int>* only = nullptr);

// The indices of the views of a split ("train", "test").
std::vector<int> ViewsOfSplit(const TrainingScene& scene, const std::string& split);

struct Weights {
  std::string path, digest;
  bool finetuned = false;
  int finetune_steps = 0;
};

// The weights infer encoded with: the absolute path it recorded (a record from before that field:
// the path as given, which the default's may still be found from).
std::string InferWeights(const InferRecord& infer);

// The weights later stages use: the fine-tuned ones once finetune is done, else infer's.
Weights ActiveWeights(const Workspace& ws, const std::string& needed_by);

// The splats later stages render with (ws/model/splats/latest.ckpt) when a finetune --method splats
// kept them; nullopt otherwise. Kept splats whose file is gone are an error naming it.
std::optional<std::string> ActiveSplats(const Workspace& ws);
// The digest of what render draws the views from: the kept splats' file, else the active weights'.
std::string RenderSourceDigest(const Workspace& ws);

// The source views' feature maps at `feature_scale` times the working resolution, as infer computes
// them and render recomputes them when infer's are stale. Enlarged (feature_scale > 1) with
// feature_source "photos", the photos are read again at that size, so the feature net sees their
// own detail (a photo smaller than that is enlarged the rest of the way); with "working", the
// working images are enlarged.
std::map<int, torch::Tensor> EncodeWorkspaceSources(Network& network, const Workspace& ws, const TrainingScene& scene,
                                                    const std::vector<int>& sources, double feature_scale, const std::string& feature_source,
                                                    bool mirrored = false);

// A progress display: a rewritten line on a terminal, a line per quarter in a log.
std::function<void(double)> Progress(const std::string& label);

// A view's file name without its extension, the stem of the files written for it.
std::string Stem(const std::string& name);

}  // namespace sparsenvs
