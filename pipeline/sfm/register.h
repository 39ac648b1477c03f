#pragma once
// The register stage: further photos (held-out targets) placed into the fixed sfm model.
#include <string>
#include <vector>

namespace sparsenvs {

struct RegisterOptions {
  std::string workspace;
  std::string images;   // further photos (e.g. held-out evaluation targets)
  void Check() const;
};

// Registers further photos into the fixed sfm model (COLMAP feature_extractor on the new photos with
// the model's camera, exhaustive_matcher, image_registrator: no bundle adjustment, so the original
// cameras do not move). The new photos become test views at normalize. Returns their names.
std::vector<std::string> RegisterPhotos(const RegisterOptions& options);

}  // namespace sparsenvs
