#pragma once
// Training scenes rendered from Sweet Home 3D furniture catalogues (Debian: sweethome3d-furniture,
// /usr/share/sweethome3d/furniture/*.sh3f: zip archives of OBJ + MTL + textures, with a
// PluginFurnitureCatalog.properties listing each model, its creator and the catalogue's licence).
//
// `sparsenvs synth --source furniture` writes, deterministically from --seed:
//   object_NNNN/   one model normalised to the unit sphere, views on the sphere or the upper
//                  hemisphere at NeRF-synthetic-like radii and fields of view (Blender format);
//   forward_NNNN/  several models standing on a textured floor before a textured wall, seen from a
//                  jittered grid of forward-looking cameras (LLFF format, near/far from the depths);
// each with a scene.json naming its models and licences, and manifest.json over the whole folder.
// Scenes are written to a staging folder and renamed when complete, so a rerun skips the finished
// ones and redoes only what an interruption cut off.
#include <Eigen/Core>
#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/datagen/mesh.h"

namespace sparsenvs {

struct FurnitureModel {
  std::filesystem::path archive;  // the .sh3f file
  std::string catalogue;          // the catalogue's name
  std::string licence;            // the catalogue's licence line
  std::string id, name, creator;  // from the catalogue
  std::string entry;              // the OBJ's path inside the archive (no leading '/')
  Eigen::Matrix3f rotation = Eigen::Matrix3f::Identity();  // the catalogue's modelRotation (row-major)
};

// Every model of every *.sh3f in `dir` (or of the one archive `dir` names), archives in name order,
// models in catalogue order. Throws sparsenvs::Error naming the archive when one cannot be read.
std::vector<FurnitureModel> ReadFurnitureCatalogues(const std::filesystem::path& dir);

// True for a model that one of the NeRF-synthetic evaluation scenes was made from (those scenes
// are Blend Swap models; the catalogues hold one of them, the "hotdog" by erickfree): such models
// are never rendered for training. Matched by creator, case-insensitively.
bool IsEvaluationModel(const FurnitureModel& model);

// Loads the model's OBJ, its materials and textures; y-up as in the files, the catalogue rotation
// applied, not yet normalised. Throws sparsenvs::Error with the reason (to be logged and skipped).
Mesh LoadFurnitureModel(const FurnitureModel& model);

// Java .properties text (ISO-8859-1, \uXXXX escapes, line continuations) as key -> UTF-8 value.
std::vector<std::pair<std::string, std::string>> ParseProperties(const std::string& text);

struct FurnitureOptions {
  std::string source = "/usr/share/sweethome3d/furniture";  // folder of .sh3f archives, or one archive
  std::string kind = "object";                              // "object" or "forward"
  std::string out;
  int count = 0;               // scenes; object scene i shows model i of the seeded shuffle (wrapping around)
  int first = 0;               // the scenes are numbered first .. first + count - 1, each as a run from 0 would render it
  int seed = 0;
  int views = 0;               // 0: 50 object, 30 forward
  int width = 0, height = 0;   // 0: 400 x 400 object, 400 x 300 forward
  std::string background = "white";  // object scenes: "white" (PNG alpha kept) or "random" (a colour per scene, opaque)
  int jobs = 0;                // scenes rendered at once; 0: the core count
  void Check() const;          // throws sparsenvs::Error
};

struct FurnitureReport {
  int written = 0, already_there = 0, skipped = 0;
  double seconds = 0;
};

FurnitureReport SynthesizeFurniture(const FurnitureOptions& options);

}  // namespace sparsenvs
