#pragma once
// The infer stage: the weights chosen and checked, each source view's feature map computed once.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "io/workspace.h"
#include "pipeline/common/stage_record.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"

namespace sparsenvs {

struct InferOptions {
  std::string workspace;
  std::string checkpoint = kDefaultCheckpoint;
  int resolution = 504;  // longest image side the network works at, at most the images' own
  double feature_scale = kDefaultFeatureScale;  // sources encoded at this multiple of the working resolution (EncodeView)
  std::string feature_source = "working";  // above scale 1: "working" images enlarged, or "photos" read again at that size
  bool resolution_given = false;  // the user gave the resolution: above the images' size it is an error, not a limit
  void Check() const;
};
// The infer stage's record. A record without feature_scale or feature_source is from before those
// options: its sources were encoded at the working resolution from the working images.
struct InferRecord {
  std::string checkpoint;  // as given (what `run` compares)
  int resolution = 504;
  double feature_scale = 1;
  std::string feature_source = "working";
  std::string weights_path;  // the weights found from `checkpoint`, absolute (InferWeights)
  static InferRecord Of(const InferOptions& o) { return {o.checkpoint, o.resolution, o.feature_scale, o.feature_source, ""}; }
  template <typename F>
  static void Fields(F&& f) {
    f("checkpoint", &InferRecord::checkpoint, Recorded::kAlways), f("resolution", &InferRecord::resolution, Recorded::kAlways),
        f("feature_scale", &InferRecord::feature_scale, Recorded::kAlways),
        f("feature_source", &InferRecord::feature_source, Recorded::kAlways),
        f("weights_path", &InferRecord::weights_path, Recorded::kResolved);
  }
};
// The record of the workspace's infer stage; an error naming `needed_by` unless it is done.
InferRecord RequireInfer(const Workspace& ws, const std::string& needed_by);

// Writes ws/model/features.ckpt (each source view's feature map, tied to the weights' digest);
// render encodes and rays sample the sources at infer's resolution and feature scale.
void Infer(const InferOptions& options);
// A resolution the user gave must not exceed the longest side of the images it is for: refused
// naming `image` (the default resolution is a limit and never refused).
void CheckResolutionWithin(int resolution, int longest_side, const std::filesystem::path& image);

}  // namespace sparsenvs
