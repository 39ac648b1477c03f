#pragma once
// The camera path of the render stage's video.
#include <string>
#include <vector>

#include "io/camera.h"
#include "pipeline/render/training_data.h"

namespace sparsenvs {

// The camera path through `views` of the scene, by `kind`:
//  "spiral": LLFF's spiral (two turns around the average camera, radii from the 90th percentile of
//    the camera offsets, looking at LLFF's focus depth);
//  "orbit": a circle around the point nearest every optical axis, at the cameras' mean height and
//    at orbit_radius from that point's vertical axis (0: the cameras' mean distance from it);
//  "through-sources": from source to source in the order of their centres along the direction they
//    spread most, a Catmull-Rom spline in position and slerp in rotation, the first frame at the
//    first source and the last at the last;
//  "auto": spiral for forward-facing scenes, orbit for object scenes.
std::vector<Rigid3> CameraPath(const TrainingScene& scene, const std::vector<int>& views, int frames, const std::string& kind = "auto",
                               double orbit_radius = 0);
// Throws sparsenvs::Error unless kind is one of the above.
void CheckPathKind(const std::string& kind);

}  // namespace sparsenvs
