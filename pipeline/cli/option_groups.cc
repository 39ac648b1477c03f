#include "pipeline/cli/option_groups.h"

#include <string>

namespace sparsenvs::cli {

void AddWorkspace(po::options_description& d, std::string* workspace, const char* what) {
  Flags(d).Required("workspace", workspace, what);
}

void AddCheckpoint(po::options_description& d, std::string* checkpoint) {
  Flags(d).Value("checkpoint", checkpoint, "weights");
}

void AddFeatureScale(po::options_description& d, double* feature_scale) {
  Flags(d)
      .Value("feature-scale", feature_scale,
          "sources encoded at this multiple of the working resolution (above 1: enlarged, finer feature maps)");
}

void AddEncoding(po::options_description& d, int* resolution, bool* resolution_given, double* feature_scale, std::string* feature_source) {
  // No default_value: the notifier runs only for a value on the command line.
  const std::string help = "longest image side the network works at (default " + std::to_string(*resolution) +
                           ", or the photos' own size where smaller; a value above the photos' size is refused)";
  d.add_options()("resolution", po::value<int>()->value_name("N")->notifier([resolution, resolution_given](int v) {
    *resolution = v;
    *resolution_given = true;
  }), help.c_str());
  AddFeatureScale(d, feature_scale);
  Flags(d)
      .Value("feature-source", feature_source,
          "above scale 1, encode the working images enlarged (working) or the photos read again at that size (photos: their "
          "own detail)");
}

void AddSamples(po::options_description& d, int* coarse, int* fine) {
  Flags(d)
      .Value("coarse-samples", coarse, "coarse samples per ray (0: the weights')")
      .Value("fine-samples", fine, "fine samples per ray (-1: the weights')");
}

void AddSurfaceSampling(po::options_description& d, int* samples, int* context, double* scale) {
  Flags(d)
      .Value("surface-samples", samples,
          "sample each pixel only inside the surface interval a low-resolution pass finds, this many samples (0: off)")
      .Value("surface-context", context, "and this many more over the whole ray (unused with --surface-samples 0)")
      .Value("surface-scale", scale, "the low-resolution pass's fraction of the size");
}

void AddRays(po::options_description& d, double* render_scale, bool* mirror_average, int* chunk_rays) {
  if (render_scale)
    Flags(d).Value("render-scale", render_scale, "rays at this fraction of the resolution, upsampled");
  if (mirror_average)
    Flags(d)
        .Switch("mirror-average", mirror_average, "also render in the mirrored scene, flip it back and average the two (twice the time)");
  if (chunk_rays) Flags(d).Value("chunk-rays", chunk_rays, "rays rendered at once");
}

void AddCameraPath(po::options_description& d, int* frames, int* size, std::string* video, std::string* kind, double* orbit_radius) {
  Flags(d)
      .Value("path-frames", frames, "camera-path frames (0: no video)")
      .Value("path-size", size, "longest side of the video frames")
      .Value("path", kind,
          "auto (spiral for forward-facing scenes, orbit for objects), spiral, orbit or through-sources (spline through the sources)")
      .Value("orbit-radius", orbit_radius, "orbit radius in the workspace's units (0: the cameras' mean)")
      .Value("video", video, "auto (MP4 through ffmpeg, GIF without it), mp4 or gif");
}

void AddColmapPhotos(po::options_description& d, std::string* camera_model, double* focal_px, int* max_image_size, int* max_num_features) {
  Flags(d)
      .Value("camera-model", camera_model, "COLMAP camera model")
      .Value("focal-px", focal_px, "focal prior in pixels (0: EXIF)")
      .Value("max-image-size", max_image_size, "longest side of the photos as used")
      .Value("max-num-features", max_num_features, "SIFT features per photo");
}

void AddSfmGroup(po::options_description& d, SfmOptions* o) {
  AddColmapPhotos(d, &o->camera_model, &o->focal_px, &o->max_image_size, &o->max_num_features);
  Flags(d)
      .Switch("refine-focal", &o->refine_focal,
          "let bundle adjustment refine focal and distortion (always, when the focal is only a guess: no EXIF focal, no --focal-px; then, with 3 photos or "
          "more, the mapper runs from 0.5, 0.8, 1.2 and 2 x the longer side and keeps the run with the lowest reprojection error)")
      .Value("init-min-tri-angle", &o->init_min_tri_angle_deg, "degrees")
      .Value("init-min-num-inliers", &o->init_min_num_inliers, "initial pair inliers")
      .Value("mapper", &o->mapper, "auto (COLMAP's mapper, then the few-view solver if it places fewer than all photos), colmap or own");
}

void AddInferGroup(po::options_description& d, InferOptions* o) {
  AddCheckpoint(d, &o->checkpoint);
  AddEncoding(d, &o->resolution, &o->resolution_given, &o->feature_scale, &o->feature_source);
}

void AddRenderGroup(po::options_description& d, RenderStageOptions* o) {
  AddRays(d, &o->render_scale, &o->mirror_average, &o->chunk_rays);
  Flags(d).Value("termination", &o->termination, "early ray termination threshold (0: off)");
  AddSamples(d, &o->coarse_samples, &o->fine_samples);
  AddSurfaceSampling(d, &o->surface_samples, &o->surface_context, &o->surface_scale);
  AddCameraPath(d, &o->path_frames, &o->path_size, &o->video, &o->path, &o->orbit_radius);
  Flags(d)
      .Value("path-render-scale", &o->path_render_scale, "the camera path's rays at this fraction of the frame size, upsampled")
      .Value("depth-format", &o->depth_format, "depth as data beside each preview: none, png16, npy or pfm")
      .Value("depth-units", &o->depth_units,
          "workspace (its units) or photos (the sfm model's units, or an imported scene's own: scene/normalization.json)")
      .Switch("point-cloud", &o->point_cloud, "also a coloured point cloud <view>.ply from each render's depth");
}

void AddEvalGroup(po::options_description& d, EvalStageOptions* o) {
  Flags(d).Optional("lpips", &o->lpips, "TorchScript LPIPS module: forward(a, b) on [1,3,H,W] in [-1,1]");
}

void AddStepThreads(po::options_description& d, int* step_threads) {
  Flags(d)
      .Value("step-threads", step_threads,
          "threads a step's rays are spread over (0: LibTorch's thread count; 1: the whole step as one autograd graph)");
}

void AddSwitchWithAlias(po::options_description& d, const char* flag, const char* alias, bool* value, const char* help) {
  // Each spelling sets the field when given; neither clears it, so their order does not matter.
  d.add_options()(flag, po::bool_switch()->notifier([value](bool on) { *value = *value || on; }), help)(
      alias, po::bool_switch()->notifier([value](bool on) { *value = *value || on; }), (std::string("the same as --") + flag).c_str());
}

void AddIntWithAlias(po::options_description& d, const char* flag, const char* alias, int* value, const char* help) {
  // Neither spelling stores a default, so that one left out cannot overwrite the other; the field
  // keeps its value unless one is given.
  const auto set = [value](int v) { *value = v; };
  d.add_options()(flag, po::value<int>()->notifier(set), (std::string(help) + " (default: " + std::to_string(*value) + ")").c_str())(
      alias, po::value<int>()->notifier(set), (std::string("the same as --") + flag).c_str());
}

}  // namespace sparsenvs::cli
