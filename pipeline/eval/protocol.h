#pragma once
// The evaluation protocols' scenes: which views are the targets and which are their sources.
#include <string>
#include <vector>

#include "pipeline/render/training_data.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"

namespace sparsenvs {

// An evaluation scene of docs/design.md §5 in memory: LLFF at images_8 (test views index % 8 == 0) or
// Blender at 400 x 400 on white (transforms_test.json), with its test and candidate source views.
struct ProtocolScene {
  TrainingScene data;
  bool llff = true;
  std::vector<int> test, train;
  // The protocol's sources for a test view: the `count` nearest train views, by camera-centre
  // distance (LLFF) or viewing-direction angle (Blender) whatever the scene's kind: an LLFF folder of
  // an inward-facing capture still follows the LLFF rule.
  std::vector<int> SourcesFor(int target, int count = 3) const {
    return NearestViews(data, target, train, count, llff ? Nearness::kCentreDistance : Nearness::kViewAngle);
  }
  // The sparse-input protocol's sources, the same for every test view (RegNeRF's choice, which
  // FreeNeRF, FSGS and their peers report on). LLFF: of the train views in file order, those at
  // round(linspace(0, n - 1, count)), rounding halves to even as Python's round does. Blender:
  // the first `count` of DietNeRF's fixed list of transforms_train.json frames (26, 86, 2, 55, 75,
  // 93, 16, 73), spread around the object; a scene with fewer train frames than that list needs
  // takes the LLFF rule over its train frames. Throws Error when the scene has fewer than `count`
  // candidates or no test view.
  std::vector<int> FixedSources(int count) const;
  // The sources of a test view under `config`: FixedSources(source_views) or SourcesFor.
  std::vector<int> Sources(int target, const ViewConfig& config) const {
    return config.fixed_sources ? FixedSources(config.source_views) : SourcesFor(target, config.source_views);
  }
};

// The indices round(linspace(0, n - 1, count)) of the sparse-input protocol, halves rounded to
// even (Python's round). Needs 1 <= count <= n.
std::vector<int> SpreadIndices(int n, int count);

// How eval-llff / eval-blender choose each test view's sources: "nearest3" (each its own 3 nearest
// views), "sparse3" or "sparse2" (the same 3 or 2 for all, FixedSources).
struct SourceProtocol {
  std::string name = "nearest3";
  bool fixed() const { return name != "nearest3"; }
  int count() const { return name == "sparse2" ? 2 : 3; }
};
// Throws Error naming the three when `name` is none of them.
SourceProtocol ParseSourceProtocol(const std::string& name);
// The longest side an LLFF folder without images_8/ is scored at: that of LLFF's images_8 (504x378).
constexpr int kProtocolMaxSize = 504;
// protocol: "llff" (images_8/ when the folder has it, else its images at most kProtocolMaxSize on
// the longest side) or "blender" (400x400).
ProtocolScene LoadProtocolScene(const std::string& dir, const std::string& protocol);

}  // namespace sparsenvs
