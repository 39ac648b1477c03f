#pragma once
// The infer stage: the weights chosen and checked, each source view's feature map computed once.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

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
// Writes ws/model/features.ckpt (each source view's feature map, tied to the weights' digest);
// render encodes and rays sample the sources at infer's resolution and feature scale.
void Infer(const InferOptions& options);
// The options as the infer record's params name them (what `run` compares to decide whether the
// stage is up to date).
nlohmann::json InferParams(const InferOptions& options);
// A resolution the user gave must not exceed the longest side of the images it is for: refused
// naming `image` (the default resolution is a limit and never refused).
void CheckResolutionWithin(int resolution, int longest_side, const std::filesystem::path& image);

}  // namespace sparsenvs
