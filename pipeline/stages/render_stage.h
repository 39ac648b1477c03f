#pragma once
// The render stage: stills of the target views with their depth, and a camera-path video.
#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/common/stage_record.h"

namespace sparsenvs {

struct RenderStageOptions {
  std::string workspace;
  int coarse_samples = 0;    // 0: the weights'
  int fine_samples = -1;     // -1: the weights'
  // Sampling where the surface is (RenderImage; 0: off, the weights' coarse + fine samples): 24 in
  // each pixel's interval and 16 over its ray, within 0.1 dB of full sampling on the validation
  // scenes and on fern and lego at 1.7-1.8x the speed (docs/benchmarks.md).
  int surface_samples = 24, surface_context = 16;
  double surface_scale = 0.25;                   // SurfaceGuide::scale
  double render_scale = 1;   // rays cast at this fraction of the working resolution, upsampled (see bench)
  double path_render_scale = 0.5;  // the camera path's rays, a fraction of the frame size (small frames in motion)
  double termination = 1e-4; // early ray termination threshold in the fine pass (0: off)
  int path_frames = 30;      // camera-path video frames (0: no video)
  int path_size = 256;       // longest side of the video frames
  std::string path = "auto"; // the path's kind (CameraPath: auto, spiral, orbit, through-sources)
  double orbit_radius = 0;   // orbit: distance from the centre's vertical axis (0: the cameras' mean)
  std::string video = "auto";  // auto: MP4 through ffmpeg, GIF without it; mp4; gif
  int chunk_rays = 1024;
  bool mirror_average = false;  // stills and path frames also rendered in the mirrored scene and averaged (ViewConfig)
  // A camera file (ReadCameraFile: transforms.json, nerfstudio camera_path.json, cameras.json) to
  // render instead of the stills and the path, into renders/<cameras_name>/ (default: the file's
  // stem); the stills, the path and the render stage's record stay as they are.
  std::string cameras, cameras_name;
  std::string frames;  // with cameras: the frames "A:B[:STEP]" (SelectFrames) of the file; empty: all
  // Depth as data beside each colour-mapped preview: none, png16 (round(depth / units_per_count),
  // the unit per count in stills.json / cameras.json), npy or pfm (float32): the expected camera
  // z-depth, in the workspace's units or the photos' (through scene/normalization.json: the sfm
  // model's units, or an imported scene's own).
  std::string depth_format = "none", depth_units = "workspace";
  bool point_cloud = false;  // also <view>.ply: each pixel of opacity >= 0.5 at its depth, coloured, in the same units' frame
  void Check() const;
};
// Target views: the registered held-out photos, or, when there are none, each source view rendered
// from the others (leave-one-out). Writes ws/renders/{views/*.png, stills.json, path/*.png, path.mp4 or
// path.gif, path.json}; path.json is the path in nerfstudio's camera_path.json format (camera_to_world
// in the workspace's frame, OpenGL axes; fov vertical in degrees), for `render --cameras` again.
void RenderStage(const RenderStageOptions& options);

// The folder name `render --cameras` writes into: cameras_name, or the file's stem (+ "_cameras"
// where the stem is one of the render stage's own outputs: path.json renders into path_cameras/);
// throws unless it is a plain name that the render stage's own outputs do not use.
std::string CamerasFolderName(const RenderStageOptions& options);

// Sampling where the surface is, as the render record names it (all 0: off).
struct RenderSurfaceSampling {
  int samples = 0, context = 0;
  double scale = 0;
  template <typename F>
  static void Fields(F&& f) {
    f("samples", &RenderSurfaceSampling::samples, Recorded::kAlways), f("context", &RenderSurfaceSampling::context, Recorded::kAlways),
        f("scale", &RenderSurfaceSampling::scale, Recorded::kAlways);
  }
};

// What the render stage records for its options and weights: an option that changes the output
// reruns it. The options added after the first records are written only when set, and a record
// without one reads as what the stage did before it: no mirrored average, no depth data, no point
// cloud, the automatic path, the cameras' mean orbit radius, full sampling along each ray.
struct RenderRecord {
  std::string weights_digest;
  double render_scale = 1, termination = 0, path_render_scale = 0;
  int coarse_samples = 0, fine_samples = 0, path_frames = 0, path_size = 0;
  std::string video;
  bool mirror_average = false, point_cloud = false;
  std::string depth_format = "none", depth_units;  // depth_units only with depth data or a point cloud
  std::string path = "auto";
  double orbit_radius = 0;
  RenderSurfaceSampling surface_sampling;
  static RenderRecord Of(const RenderStageOptions& o, const std::string& weights_digest);
  template <typename F>
  static void Fields(F&& f) {
    f("weights_digest", &RenderRecord::weights_digest, Recorded::kAlways), f("render_scale", &RenderRecord::render_scale, Recorded::kAlways),
        f("termination", &RenderRecord::termination, Recorded::kAlways),
        f("coarse_samples", &RenderRecord::coarse_samples, Recorded::kAlways),
        f("fine_samples", &RenderRecord::fine_samples, Recorded::kAlways), f("path_frames", &RenderRecord::path_frames, Recorded::kAlways),
        f("path_size", &RenderRecord::path_size, Recorded::kAlways),
        f("path_render_scale", &RenderRecord::path_render_scale, Recorded::kAlways), f("video", &RenderRecord::video, Recorded::kAlways),
        f("mirror_average", &RenderRecord::mirror_average, Recorded::kWhenSet),
        f("depth_format", &RenderRecord::depth_format, Recorded::kWhenSet),
        f("depth_units", &RenderRecord::depth_units, Recorded::kWhenSet),
        f("point_cloud", &RenderRecord::point_cloud, Recorded::kWhenSet), f("path", &RenderRecord::path, Recorded::kWhenSet),
        f("orbit_radius", &RenderRecord::orbit_radius, Recorded::kWhenSet),
        f("surface_sampling", &RenderRecord::surface_sampling, Recorded::kWhenSet);
  }
};

// Throws sparsenvs::Error unless `video` is auto, mp4 or gif.
void CheckVideoFormat(const std::string& video);

}  // namespace sparsenvs
