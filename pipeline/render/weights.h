#pragma once
// Where the weights a command renders with are: the shipped default, in the source tree or beside an
// installed binary. The paths come from the top-level CMakeLists.txt (SPARSENVS_DEFAULT_WEIGHTS,
// SPARSENVS_INSTALLED_WEIGHTS_DIR), which the install rule reads too.
#include <string>

namespace sparsenvs {

// The shipped weights every command renders with unless told otherwise (relative to the repository):
// the mean of the shipped run's step-20001 weights and of its five branches with the same network
// (examples/weights/AVERAGE_COMMAND.sh; docs/experiments.md, "Averaged weights"), grown with a position code for
// the ray attention and trained on 16000 steps (docs/experiments.md, "Positions on the ray"), then
// 6000 steps more with 60 procedural assemblies among the scenes and 6000 more with 200 of them
// rendered at 400x400 (examples/weights/DEFAULT_COMMAND.sh; docs/training.md, whose lineage says
// where git keeps the intermediate copies).
constexpr char kDefaultCheckpoint[] = SPARSENVS_DEFAULT_WEIGHTS;  // CMakeLists.txt: SPARSENVS_DEFAULT_WEIGHTS

// Where `cmake --install` puts the default weights, relative to the prefix (the binary is in bin/).
constexpr char kInstalledWeightsDir[] = SPARSENVS_INSTALLED_WEIGHTS_DIR;  // CMakeLists.txt, as above

// The weights file a command was given, as an absolute path, so that a workspace's stages can be
// run from any directory. The default (kDefaultCheckpoint, relative) is looked for in the current
// directory, then beside an installed binary (<prefix>/bin/sparsenvs finds
// <prefix>/share/sparsenvs/weights/<file>), then in the source tree the binary was built from. A path
// that is not found is returned as given, for the caller's "not found" error.
std::string LocateWeights(const std::string& path);

}  // namespace sparsenvs
