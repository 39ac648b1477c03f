#pragma once
// `sparsenvs synth`: procedural scenes with exact cameras (textured spheres, boxes and planes under
// Lambert + ambient shading), written as LLFF (forward-facing) or Blender (object-centric) scenes.
// They are training data, the role the paper's rendered object collection plays, and test fixtures.
#include <string>

namespace sparsenvs {

struct SynthOptions {
  int seed = 0;
  std::string kind = "forward";  // "forward": LLFF grid of cameras before a wall; "object": Blender, views on a hemisphere
  std::string out;               // scene folder (created; refused if it already holds a scene)
  int views = 0;                 // 0: 20 forward, 40 object
  int width = 0, height = 0;     // 0: 252 x 189 forward, 200 x 200 object
  double baseline = 1;           // forward: scales the camera grid's spacing (1: LLFF-like, 2-3 % of the depth)
  void Check() const;            // throws sparsenvs::Error
};

// Deterministic given the options. Returns the number of views written.
int Synthesize(const SynthOptions& options);

}  // namespace sparsenvs
