#pragma once
// Import stages: an existing scene with known cameras (LLFF, Blender, instant-ngp) enters the
// workspace at the normalize stage's outputs, so every later stage sees one format.
#include <string>

#include "io/scene.h"
#include "io/workspace.h"

namespace sparsenvs {

struct ImportLlffOptions {
  std::string scene;      // folder with poses_bounds.npy and images*/
  std::string workspace;
  int factor = 8;         // images_<factor>/ (1: images/)
  void Check() const;     // throws sparsenvs::Error
};

struct ImportBlenderOptions {
  std::string scene;      // folder with transforms_{train,val,test}.json
  std::string workspace;
  int resolution = 400;   // output width; RGBA is composited on white and area-downsampled
  void Check() const;
};

struct ImportTransformsOptions {
  std::string file;       // instant-ngp transforms.json
  std::string workspace;
  double near = 0, far = 0;  // 0: derived from the camera geometry (the format stores no bounds)
  bool require_images = false;  // refuse a frame whose image is missing (default: skipped, with a count)
  void Check() const;
};

// Each reads and checks the whole input (every image decoded) before it writes anything; the
// workspace's images/ and scene/ are then replaced by renames. Returns the imported scene.
Scene ImportLlff(const ImportLlffOptions& options);
Scene ImportBlender(const ImportBlenderOptions& options);
Scene ImportTransforms(const ImportTransformsOptions& options);

}  // namespace sparsenvs
