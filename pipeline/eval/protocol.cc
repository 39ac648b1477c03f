#include "pipeline/eval/protocol.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iterator>

#include "io/check.h"
#include "io/llff.h"
#include "io/transforms_json.h"

namespace sparsenvs {
namespace fs = std::filesystem;

ProtocolScene LoadProtocolScene(const std::string& dir, const std::string& protocol) {
  ProtocolScene p;
  p.llff = protocol == "llff";
  // LLFF's own scenes are scored on images_8/ as they are; an LLFF folder without it (one that
  // `prepare` wrote) on its images brought to the network's working size.
  const bool llff_release = fs::is_directory(fs::path(dir) / "images_8");
  const Scene scene = !p.llff ? LoadBlenderScene(dir, 400) : LoadLlffScene(dir, llff_release ? 8 : DetectLlffFactor(dir));
  p.data = MakeTrainingScene(scene, fs::path(dir).filename().string(), !p.llff ? 400 : llff_release ? 100000 : kProtocolMaxSize);
  for (size_t i = 0; i < p.data.views.size(); ++i) (p.data.views[i].split == "test" ? p.test : p.train).push_back(static_cast<int>(i));
  return p;
}

std::vector<int> SpreadIndices(int n, int count) {
  SNV_CHECK(count >= 1 && count <= n);
  std::vector<int> indices;
  // numpy's linspace: start + i * step, the last point exactly n - 1.
  const double step = count > 1 ? static_cast<double>(n - 1) / (count - 1) : 0;
  for (int i = 0; i < count; ++i) {
    const double x = i == count - 1 ? n - 1 : i * step;
    indices.push_back(static_cast<int>(std::nearbyint(x)));  // the default rounding mode: halves to even
  }
  return indices;
}

std::vector<int> ProtocolScene::FixedSources(int count) const {
  static const int kDietNerfFrames[] = {26, 86, 2, 55, 75, 93, 16, 73};
  if (test.empty()) throw Error(Msg() << data.name << ": no test view to render");
  std::vector<int> candidates;
  for (int i : train)
    if (llff || data.views[i].split == "train") candidates.push_back(i);
  const int n = static_cast<int>(candidates.size());
  if (count < 2) throw Error(Msg() << data.name << ": the sparse-input protocol takes 2 or more sources, not " << count);
  if (n < count)
    throw Error(Msg() << data.name << ": " << n << " candidate source view" << (n == 1 ? "" : "s") << ", the protocol takes " << count);
  std::vector<int> sources;
  const int dietnerf = static_cast<int>(std::size(kDietNerfFrames));
  if (!llff && count <= dietnerf && n > *std::max_element(kDietNerfFrames, kDietNerfFrames + count)) {
    for (int i = 0; i < count; ++i) sources.push_back(candidates[kDietNerfFrames[i]]);
  } else {
    for (int i : SpreadIndices(n, count)) sources.push_back(candidates[i]);
  }
  std::vector<int> sorted = sources;
  std::sort(sorted.begin(), sorted.end());
  if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end()) throw Error(Msg() << data.name << ": the protocol's sources coincide");
  return sources;
}

SourceProtocol ParseSourceProtocol(const std::string& name) {
  if (name != "nearest3" && name != "sparse3" && name != "sparse2")
    throw Error(Msg() << "unknown source protocol '" << name << "' (nearest3, sparse3 or sparse2)");
  return SourceProtocol{name};
}

}  // namespace sparsenvs
