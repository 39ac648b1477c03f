#pragma once
// The camera path of the render stage's video.
#include <vector>

#include "io/camera.h"
#include "pipeline/render/training_data.h"

namespace sparsenvs {

// The camera path a viewer expects through `views` of the scene: LLFF's spiral (two turns around the
// average camera, radii from the 90th percentile of the camera offsets, looking at LLFF's focus
// depth) for forward-facing scenes; an orbit at the cameras' mean distance and height around the
// point nearest every optical axis for object scenes.
std::vector<Rigid3> CameraPath(const TrainingScene& scene, const std::vector<int>& views, int frames);

}  // namespace sparsenvs
