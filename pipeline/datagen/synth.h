#pragma once
// `sparsenvs synth`: procedural scenes with exact cameras (textured spheres, boxes, cylinders and
// planes under Lambert + ambient shading, a Blinn-Phong highlight on glossy parts, cast shadows when
// asked), written as LLFF (forward-facing) or Blender (object-centric and assembly) scenes.
// They are training data, the role the paper's rendered object collection plays, and test fixtures.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "io/camera.h"
#include "io/llff.h"
#include "pipeline/datagen/furniture.h"

namespace sparsenvs {

struct SynthOptions {
  std::string source = "procedural";  // "procedural" (one scene into --out) or "furniture" (pipeline/datagen/furniture.h: --count scenes under --out)
  int seed = 0;
  std::string kind;  // "forward": LLFF grid of cameras before a wall; "object": Blender, views around; "assembly": as object, of many parts, thin and glossy ones among them; empty: forward (procedural), object (furniture)
  std::string out;   // procedural: the scene folder (created; refused if it already holds a scene); furniture: the folder of scenes
  int views = 0;                 // 0: 20 forward, 40 object
  int width = 0, height = 0;     // 0: 252 x 189 forward, 200 x 200 object
  double baseline = 1;           // forward: scales the camera grid's spacing (1: LLFF-like, 2-3 % of the depth)
  bool shadows = false;          // parts cast hard shadows from the light (off: lit without shadows)
  // --source furniture only:
  std::string catalogues = FurnitureOptions().source;
  int count = 0;
  int first = 0;
  std::string background = "white";
  int jobs = 0;
  void Check() const;  // throws sparsenvs::Error
  FurnitureOptions Furniture() const;
};

// Deterministic given the options. Returns the number of views written.
int Synthesize(const SynthOptions& options);

// Writes a generated scene's files into a (staging) folder in the formats the trainer reads:
// forward-facing scenes as LLFF (images/view_NNN.png + poses_bounds.npy, near/far the 0.1 and 99.9
// percentiles of the depths each view sees), object scenes as Blender (train/ and test/ PNGs with
// alpha, every 8th view a test view, transforms_{train,test}.json).
class GeneratedSceneWriter {
 public:
  GeneratedSceneWriter(std::filesystem::path dir, bool forward, const Camera& camera, double camera_angle_x);
  // rgb: CV_32FC3 in [0, 1]; alpha: CV_32F (object scenes; empty: opaque); depth: CV_32F or CV_64F
  // camera z, 0 where the view sees nothing (forward scenes; each view must see something).
  void Add(const cv::Mat& rgb, const cv::Mat& alpha, const cv::Mat& depth, const Rigid3& cam_from_world);
  void Finish();
  int views() const { return views_; }

 private:
  std::filesystem::path dir_;
  bool forward_;
  Camera camera_;
  double camera_angle_x_;
  int views_ = 0;
  std::vector<LlffRow> rows_;
  nlohmann::json frames_train_ = nlohmann::json::array(), frames_test_ = nlohmann::json::array();
};

}  // namespace sparsenvs
