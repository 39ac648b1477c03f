#include "pipeline/stages/render_stage.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <optional>
#include <opencv2/imgproc.hpp>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/digest.h"
#include "io/depth_io.h"
#include "io/gif.h"
#include "io/image_io.h"
#include "io/json_file.h"
#include "io/transforms_json.h"
#include "pipeline/common/colmap_runner.h"
#include "pipeline/common/stage.h"
#include "pipeline/stages/camera_path.h"
#include "pipeline/stages/splat_views.h"
#include "pipeline/stages/stage_inputs.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/render_image.h"
#include "pipeline/render/view_renderer.h"
#include "pipeline/render/weights.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;

void CheckVideoFormat(const std::string& video) {
  if (video != "auto" && video != "mp4" && video != "gif") throw Error(Msg() << "--video must be auto, mp4 or gif, not '" << video << "'");
}

void RenderStageOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (!(render_scale > 0 && render_scale <= 1)) throw Error("--render-scale must be in (0, 1]");
  if (!(path_render_scale > 0 && path_render_scale <= 1)) throw Error("--path-render-scale must be in (0, 1]");
  if (termination < 0 || termination >= 1) throw Error("--termination must be in [0, 1)");
  if (path_frames < 0 || path_size < 16 || chunk_rays < 1) throw Error("--path-frames >= 0, --path-size >= 16 and --chunk-rays >= 1");
  CheckVideoFormat(video);
  if (!cameras.empty()) CamerasFolderName(*this);
  if (!frames.empty() && cameras.empty()) throw Error("--frames picks frames of a camera file: give --cameras too");
  if (!frames.empty()) ParseFrameRange(frames);
  CheckPathKind(path);
  CheckSurfaceSampling(surface_samples, surface_context, surface_scale);
  CheckSampleCounts(coarse_samples, fine_samples);
  if (!(orbit_radius >= 0)) throw Error("--orbit-radius must be >= 0 (0: the cameras' mean distance)");
  if (depth_format != "none" && depth_format != "png16" && depth_format != "npy" && depth_format != "pfm")
    throw Error(Msg() << "--depth-format must be none, png16, npy or pfm, not '" << depth_format << "'");
  if (depth_units != "workspace" && depth_units != "photos")
    throw Error(Msg() << "--depth-units must be workspace or photos, not '" << depth_units << "'");
}

std::string CamerasFolderName(const RenderStageOptions& o) {
  std::string name = o.cameras_name.empty() ? fs::path(o.cameras).stem().string() : o.cameras_name;
  // renders/path.json rendered again goes to renders/path_cameras/, beside the path it came from.
  if (o.cameras_name.empty() && (name == "views" || name == "path" || name == "stills")) name += "_cameras";
  const bool plain = !name.empty() && name.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.") ==
                                          std::string::npos && name[0] != '.';
  if (!plain) throw Error(Msg() << "--name '" << name << "' must be a plain folder name (letters, digits, _ - .)");
  if (name == "views" || name == "path" || name == "stills")
    throw Error(Msg() << "--name '" << name << "' is one of the render stage's own outputs; choose another");
  return name;
}

RenderRecord RenderRecord::Of(const RenderStageOptions& o, const std::string& weights_digest) {
  RenderRecord r;
  r.weights_digest = weights_digest;
  r.render_scale = o.render_scale, r.termination = o.termination, r.path_render_scale = o.path_render_scale;
  r.coarse_samples = o.coarse_samples, r.fine_samples = o.fine_samples, r.path_frames = o.path_frames, r.path_size = o.path_size;
  r.video = o.video;
  r.mirror_average = o.mirror_average, r.point_cloud = o.point_cloud;
  r.depth_format = o.depth_format;
  if (o.depth_format != "none" || o.point_cloud) r.depth_units = o.depth_units;
  r.path = o.path;
  r.orbit_radius = o.orbit_radius;
  if (o.surface_samples > 0) r.surface_sampling = {o.surface_samples, o.surface_context, o.surface_scale};
  return r;
}

namespace {

// What every still and frame of one render stage shares: the workspace's scene, the weights, the
// sources' feature maps and how rays are cast.
struct RenderSetup {
  Weights weights;
  Checkpoint checkpoint;
  Network network{nullptr};
  TrainingScene scene, mirror;  // mirror: the scene with its sources reflected (--mirror-average)
  std::vector<int> train, test;
  double feature_scale = 1;
  std::string feature_source;
  FeatureCache cache;
  ViewConfig config;
  // --depth-units photos: x_photos = photos_from_scene * x_scene, depths divided by `scale`.
  Eigen::Matrix4d photos_from_scene = Eigen::Matrix4d::Identity();
  double scale = 1;
  // Splats that a finetune --method splats kept: every view and frame is rasterised from them.
  std::optional<Splats> splats;
  std::string splats_path, splats_digest;
  std::array<float, 3> background{0, 0, 0};
};

// A view of `scene` rasterised from the splats, as RenderView gives the network's.
ViewResult SplatResult(const RenderSetup& r, const TrainingScene& scene, int t) {
  const TrainingView& view = scene.views[t];
  const auto [near, far] = RayRange(view);
  const SplatView s = RenderSplatView(*r.splats, view.camera, view.cam_from_world, 0.5 * near, r.background);
  ViewResult v;
  v.name = view.name;
  v.rgb = s.rgb, v.depth = s.depth, v.opacity = s.opacity;
  v.near = near, v.far = far, v.seconds = s.seconds;
  return v;
}

// For --depth-units photos: the similarity from the photos' frame (the sfm model's, or an imported
// scene's own) to the workspace's, as normalize or import recorded it; read before anything is written.
void ReadPhotosFrame(const Workspace& ws, const RenderStageOptions& o, RenderSetup* r) {
  if (o.depth_units != "photos" || (o.depth_format == "none" && !o.point_cloud)) return;
  const Normalization n = ReadNormalization(ws);
  r->scale = n.scale;
  r->photos_from_scene = n.scene_from_photos.inverse();
}

// The depth file and point cloud of one render, beside `stem` (a path without extension); returns
// what stills.json records of them.
json WriteDepthData(const RenderStageOptions& o, const RenderSetup& r, const TrainingView& view, const ViewResult& v, const fs::path& stem) {
  json record = json::object();
  if (o.depth_format == "none" && !o.point_cloud) return record;
  const bool photos = o.depth_units == "photos";
  const cv::Mat depth = photos ? cv::Mat(v.depth / r.scale) : v.depth;
  record["depth_units"] = o.depth_units;
  if (o.depth_format != "none") {
    const fs::path file = stem.string() + (o.depth_format == "png16" ? std::string("_depth16.png") : "_depth." + o.depth_format);
    if (o.depth_format == "png16") {
      const double units_per_count = 1.1 * v.far / (photos ? r.scale : 1) / 65535;
      WriteDepthPng16(file, depth, units_per_count);
      record["depth_units_per_count"] = units_per_count;
    } else if (o.depth_format == "npy") {
      WriteDepthNpy(file, depth);
    } else {
      WriteDepthPfm(file, depth);
    }
    record["depth_file"] = file.filename().string();
  }
  if (o.point_cloud) {
    const Camera& c = view.camera;
    const Eigen::Matrix3d world_from_cam = view.cam_from_world.rotation.transpose();
    PointCloud cloud;
    for (int row = 0; row < v.depth.rows; ++row)
      for (int col = 0; col < v.depth.cols; ++col) {
        const double d = v.depth.at<float>(row, col);
        if (!(v.opacity.at<float>(row, col) >= 0.5f && d > 0)) continue;
        const Eigen::Vector3d in_cam(d * (col + 0.5 - c.cx) / c.fx, d * (row + 0.5 - c.cy) / c.fy, d);
        Eigen::Vector3d x = world_from_cam * in_cam + view.cam_from_world.centre;
        if (photos) x = (r.photos_from_scene * x.homogeneous()).head<3>();
        const cv::Vec3f rgb = v.rgb.at<cv::Vec3f>(row, col);
        cloud.points.push_back(x.cast<float>());
        Eigen::Matrix<uint8_t, 3, 1> colour;
        for (int k = 0; k < 3; ++k) colour[k] = static_cast<uint8_t>(std::lround(255 * std::clamp(rgb[k], 0.0f, 1.0f)));
        cloud.colours.push_back(colour);
      }
    const fs::path file = stem.string() + ".ply";
    WritePly(file, cloud);
    record["point_cloud"] = file.filename().string();
    record["points"] = cloud.points.size();
  }
  return record;
}

// The sources encoded as infer encoded them: its feature maps, or (other weights since, e.g.
// fine-tuned ones, or a removed file) the same encoding again; for --mirror-average also the
// mirror's sources, encoded from the same images (photos or working ones) reflected.
void EncodeSources(const Workspace& ws, const RenderStageOptions& o, RenderSetup* r) {
  std::map<int, torch::Tensor> maps;
  if (fs::exists(ws.FeaturesPath())) {
    const Checkpoint features = LoadCheckpoint(ws.FeaturesPath());
    if (MetaValue(features, "weights_digest", std::string()) == r->weights.digest && MetaValue(features, "feature_scale", 1.0) == r->feature_scale &&
        MetaValue(features, "feature_source", std::string("working")) == r->feature_source)
      for (int i : r->train)
        if (auto it = features.tensors.find("features/" + r->scene.views[i].name); it != features.tensors.end()) maps[i] = it->second;
  }
  if (maps.size() != r->train.size()) maps = EncodeWorkspaceSources(r->network, ws, r->scene, r->train, r->feature_scale, r->feature_source);
  for (const auto& [i, map] : maps) r->cache.Put(i, r->feature_scale, map);
  if (!o.mirror_average) return;
  for (const auto& [i, map] : EncodeWorkspaceSources(r->network, ws, r->scene, r->train, r->feature_scale, r->feature_source, true))
    r->cache.Put(i, r->feature_scale, map, true);
  r->mirror = r->scene;
  for (int i : r->train) r->mirror.views[i] = MirroredView(r->scene.views[i]);
}

RenderSetup Setup(const Workspace& ws, const RenderStageOptions& o) {
  RenderSetup r;
  r.weights = ActiveWeights(ws, "render");
  const InferRecord infer = RequireInfer(ws, "render");
  r.checkpoint = LoadCheckpoint(r.weights.path);
  r.network = NetworkFromCheckpoint(r.checkpoint, r.weights.path);
  r.network->eval();
  r.scene = WorkspaceScene(ws, infer.resolution);
  r.train = ViewsOfSplit(r.scene, "train"), r.test = ViewsOfSplit(r.scene, "test");
  if (r.train.size() < 2) throw Error(Msg() << ws.CamerasPath().string() << ": render needs at least 2 source views");
  r.feature_scale = infer.feature_scale;
  r.feature_source = infer.feature_source;
  ReadPhotosFrame(ws, o, &r);
  if (const std::optional<std::string> splats = ActiveSplats(ws)) {
    r.splats_path = *splats;
    r.splats_digest = DigestFile(*splats);
    r.splats = GetSplatState(LoadCheckpoint(*splats), *splats).splats;
    r.background = r.scene.background.value_or(std::array<float, 3>{0, 0, 0});
    if (o.mirror_average) std::printf("render: notice: --mirror-average does not apply to splats; rendering each view once\n");
    std::printf("render: from %zu splats (%s)\n", r.splats->size(), ws.Relative(*splats).c_str());
  } else {
    EncodeSources(ws, o, &r);
  }
  ViewConfig& config = r.config;
  config.render.coarse_samples = o.coarse_samples > 0 ? o.coarse_samples : r.checkpoint.config.coarse_samples;
  config.render.fine_samples = o.fine_samples >= 0 ? o.fine_samples : r.checkpoint.config.fine_samples;
  config.render.inverse_depth = r.scene.kind == SceneKind::kForwardFacing;
  SetRenderBackgrounds(r.checkpoint.config, r.scene.background, &config.render);  // the camera path's frames
  config.render.termination = o.termination;
  config.render.surface_samples = o.surface_samples;
  config.render.surface_context = o.surface_context;
  config.guide.scale = o.surface_scale;
  config.render_scale = o.render_scale;
  config.feature_scale = r.feature_scale;
  config.chunk_rays = o.chunk_rays;
  config.mirror_average = o.mirror_average;
  return r;
}

// The target views (held-out photos from their 3 nearest sources, or each source from the others)
// with their depth into `staged`; returns stills.json's "views".
json RenderStills(const RenderStageOptions& o, RenderSetup& r, const fs::path& staged) {
  fs::create_directories(renders_layout::Views(staged));
  const bool holdout = !r.test.empty();
  json stills = json::array();
  for (int t : holdout ? r.test : r.train) {
    std::vector<int> candidates;
    for (int i : r.train)
      if (i != t) candidates.push_back(i);
    const std::vector<int> sources = NearestViews(r.scene, t, candidates, 3);
    r.config.progress = Progress("render: " + r.scene.views[t].name);
    const ViewResult v = r.splats ? SplatResult(r, r.scene, t) : RenderTarget(r.network, r.scene, t, sources, r.config, &r.cache);
    SaveImageRgb(renders_layout::Still(staged, Stem(v.name)), v.rgb);
    SaveImageRgb(renders_layout::Depth(staged, Stem(v.name)), ColouriseDepth(v.depth, v.near, v.far));
    const json depth = WriteDepthData(o, r, r.scene.views[t], v, renders_layout::Views(staged) / Stem(v.name));
    json names = json::array();  // none for splats: every source is in them
    if (!r.splats)
      for (int i : sources) names.push_back(r.scene.views[i].name);
    const double rays = std::round(r.scene.width() * o.render_scale) * std::round(r.scene.height() * o.render_scale);
    stills.push_back({{"view", v.name}, {"target", holdout ? "holdout" : "leave-one-out"}, {"sources", names}, {"seconds", v.seconds},
                      {"rays_per_second", rays / v.seconds}, {"samples_per_ray", v.samples_per_ray}, {"near", v.near}, {"far", v.far}});
    stills.back().update(depth);
    if (r.splats)
      std::printf("render: %s from the splats, %.3f s\n", v.name.c_str(), v.seconds);
    else
      std::printf("render: %s from %zu sources, %.1f s (%.0f rays/s, %.1f samples/ray)\n", v.name.c_str(), sources.size(), v.seconds,
                  rays / v.seconds, v.samples_per_ray);
    std::fflush(stdout);
  }
  return stills;
}

// The frames (files `frame_pattern`, printf-style) as a video `<dir>/<stem>.mp4` through ffmpeg, or
// `<dir>/<stem>.gif` (our own encoder) when asked for or when ffmpeg is missing or fails. Returns the
// video's file name.
std::string EncodeVideo(const std::string& format, const std::vector<cv::Mat>& frames, const fs::path& frame_pattern, const fs::path& dir,
                        const std::string& stem) {
  if (format != "gif") {
    try {
      const ProcessResult result =
          RunProcess({"ffmpeg", "-y", "-loglevel", "error", "-framerate", "15", "-i", frame_pattern.string(), "-c:v", "libx264", "-pix_fmt",
                      "yuv420p", (dir / (stem + ".mp4")).string()},
                     renders_layout::FfmpegLog(dir));
      if (result.exit_status == 0) return stem + ".mp4";
      std::printf("render: ffmpeg failed (see %s); writing a GIF instead\n", renders_layout::FfmpegLog(dir).filename().c_str());
    } catch (const Error& e) {
      std::printf("render: no ffmpeg (%s); writing a GIF instead\n", e.what());
    }
    if (format == "mp4") throw Error("render: --video mp4 needs a working ffmpeg (scripts/setup.sh installs it); use --video auto or gif without it");
  }
  WriteAnimatedGif(dir / (stem + ".gif"), frames, 7);  // 7 cs: the MP4's 15 frames per second
  return stem + ".gif";
}

// The camera path's frames (rays at path_render_scale of the frame size, upsampled)
// into `staged`, and their video; returns the video's file name.
std::string RenderCameraPath(const RenderStageOptions& o, RenderSetup& r, const fs::path& staged) {
  fs::create_directories(renders_layout::Frames(staged));
  const std::vector<Rigid3> path = CameraPath(r.scene, r.train, o.path_frames, o.path, o.orbit_radius);
  const TrainingView& first = r.scene.views[r.train.front()];
  const double scale = static_cast<double>(o.path_size) / std::max(r.scene.width(), r.scene.height());
  const int width = std::max(2, 2 * static_cast<int>(std::lround(r.scene.width() * scale / 2)));  // even sizes for H.264
  const int height = std::max(2, 2 * static_cast<int>(std::lround(r.scene.height() * scale / 2)));
  const int rw = std::max(2, static_cast<int>(std::lround(width * o.path_render_scale)));
  const int rh = std::max(2, static_cast<int>(std::lround(height * o.path_render_scale)));
  const Camera camera = first.camera.Scaled(rw, rh);
  // The path as nerfstudio's camera_path.json, at the frames' size, for editing and rendering again.
  {
    const Camera frame_camera = first.camera.Scaled(width, height);
    json entries = json::array();
    for (const Rigid3& pose : path) {
      const Eigen::Matrix4d m = OpenGlCamToWorld(pose);
      json flat = json::array();
      for (int row = 0; row < 4; ++row)
        for (int col = 0; col < 4; ++col) flat.push_back(m(row, col));
      entries.push_back({{"camera_to_world", flat}, {"fov", 2 * std::atan(0.5 * height / frame_camera.fy) * 180 / M_PI},
                         {"aspect", static_cast<double>(width) / height}});
    }
    WriteFileAtomic(renders_layout::PathJson(staged),
                    json{{"camera_type", "perspective"}, {"render_width", width}, {"render_height", height}, {"fps", 15},
                         {"seconds", path.size() / 15.0}, {"camera_path", entries},
                         {"note", "sparsenvs render: camera_to_world in the workspace's frame (the frame of export --format transforms)"}}
                            .dump(1) + "\n");
  }
  const std::optional<SourceViews> sources =
      r.splats ? std::nullopt : std::optional<SourceViews>(r.cache.Sources(r.network, r.scene, r.train, r.feature_scale));
  const std::optional<SourceViews> mirrored = o.mirror_average && !r.splats
                                                  ? std::optional<SourceViews>(r.cache.Sources(r.network, r.mirror, r.train, r.feature_scale, true))
                                                  : std::nullopt;
  double near = 1e300, far = 0;
  for (int i : r.train) near = std::min(near, RayRange(r.scene.views[i]).first), far = std::max(far, RayRange(r.scene.views[i]).second);
  const RenderOptions& render = r.config.render;
  const auto progress = Progress("render: camera path");
  std::vector<cv::Mat> frames;
  for (size_t f = 0; f < path.size(); ++f) {
    RenderedImage image;
    if (r.splats) {
      // Splats are cheap: the frames are rasterised at their full size.
      image.rgb = RenderSplatView(*r.splats, first.camera.Scaled(width, height), path[f], 0.5 * near, r.background).rgb;
    } else {
      image = RenderImage(r.network, *sources, ToTensors(camera, path[f]), rw, rh, near, far, render, o.chunk_rays, {}, r.config.guide);
    }
    if (mirrored)
      AverageWithMirrored(&image, RenderImage(r.network, *mirrored, ToTensors(MirroredCamera(camera), MirroredPose(path[f])), rw, rh, near,
                                              far, render, o.chunk_rays, {}, r.config.guide));
    cv::Mat frame = image.rgb;
    if (frame.cols != width || frame.rows != height) cv::resize(image.rgb, frame, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
    char name[32];
    std::snprintf(name, sizeof(name), "%03zu.png", f);
    SaveImageRgb(renders_layout::Frame(staged, name), frame);
    frames.push_back(frame);
    progress(static_cast<double>(f + 1) / path.size());
  }
  return EncodeVideo(o.video, frames, renders_layout::Frame(staged, "%03d.png"), staged, "path");
}

// The cameras of a camera file, each as a view of the scene at the working size (at most the
// working resolution on its longer side, distortion left out as for the photos), rendered from its 3
// nearest sources with the stills' settings into renders/<name>/; a video when there are 8 or more.
void RenderCameras(const Workspace& ws, const RenderStageOptions& o, const std::vector<CameraFrame>& frames, RenderSetup& r) {
  const std::string name = CamerasFolderName(o);
  const int working = std::max(r.scene.width(), r.scene.height());
  double near = 1e300, far = 0;  // for cameras the file gives no bounds: the sources' together
  for (int i : r.train) near = std::min(near, r.scene.views[i].near), far = std::max(far, r.scene.views[i].far);
  TrainingScene scene = r.scene;
  bool dropped_distortion = false;
  for (const CameraFrame& f : frames) {
    TrainingView v;
    v.name = f.name;
    v.split = "camera";
    Camera camera = f.camera;
    dropped_distortion = dropped_distortion || camera.has_distortion();
    camera.distortion = {0, 0, 0, 0};
    const cv::Size size = WorkingSize(camera.width, camera.height, working);
    v.camera = camera.Scaled(size.width, size.height);
    v.cam_from_world = f.cam_from_world;
    v.tensors = ToTensors(v.camera, v.cam_from_world);
    v.near = f.near > 0 ? f.near : near;
    v.far = f.far > 0 ? f.far : far;
    scene.views.push_back(v);
  }
  if (dropped_distortion) std::printf("render: notice: %s: lens distortion left out; the views are rendered as pinhole cameras\n", o.cameras.c_str());
  const fs::path target = renders_layout::Cameras(ws.RendersDir(), name);
  fs::create_directories(ws.RendersDir());
  StagedDirectory staged(target);
  {
    Scene rendered;
    rendered.kind = scene.kind;
    json depth_files = json::object();
    std::vector<cv::Mat> images;
    for (size_t k = 0; k < frames.size(); ++k) {
      const int t = static_cast<int>(r.scene.views.size() + k);
      const std::vector<int> sources = NearestViews(scene, t, r.train, 3);
      r.config.progress = Progress("render: " + o.cameras + " " + frames[k].name);
      const ViewResult v = r.splats ? SplatResult(r, scene, t) : RenderView(r.network, scene, t, sources, r.config, &r.cache);
      SaveImageRgb(staged / (v.name + ".png"), v.rgb);
      SaveImageRgb(staged / (v.name + "_depth.png"), ColouriseDepth(v.depth, v.near, v.far));
      depth_files[v.name] = WriteDepthData(o, r, scene.views[t], v, staged / v.name);
      images.push_back(v.rgb);
      SceneView out;
      out.name = v.name + ".png";
      out.camera = out.source_camera = scene.views[t].camera;
      out.cam_from_world = scene.views[t].cam_from_world;
      out.near = scene.views[t].near, out.far = scene.views[t].far;
      out.split = "test";
      rendered.views.push_back(out);
    }
    WriteSceneJson(rendered, staged / "cameras.json");
    if (!depth_files.empty() && !depth_files.begin()->empty()) WriteFileAtomic(staged / "depth.json", depth_files.dump(1) + "\n");
    std::string video;
    if (frames.size() >= 8) video = EncodeVideo(o.video, images, staged / "%04d.png", staged.path(), name);
    staged.Commit();
    std::printf("render: %zu views of %s into %s%s\n", frames.size(), o.cameras.c_str(), ws.Relative(target).c_str(),
                video.empty() ? "" : (" (+ " + video + ")").c_str());
  }
}


// The folders `render --cameras` wrote into the renders (every folder but the stills' and the path's,
// names CamerasFolderName refuses) are kept when the stage renders again: hard-linked into the staged folder, so the old ones stay
// whole until the swap.
void CarryCameraRenders(const fs::path& renders, const fs::path& staged) {
  if (!fs::is_directory(renders)) return;
  for (const auto& entry : fs::directory_iterator(renders)) {
    const std::string name = entry.path().filename().string();
    const bool own = entry.path() == renders_layout::Views(renders) || entry.path() == renders_layout::Frames(renders);
    if (!entry.is_directory() || own || fs::exists(staged / name) || name.find(".tmp-") != std::string::npos) continue;
    fs::copy(entry.path(), staged / name, fs::copy_options::recursive | fs::copy_options::create_hard_links);
  }
}

}  // namespace

void RenderStage(const RenderStageOptions& o) {
  const StageStart start(o.workspace);
  const Workspace& ws = start.ws;
  if (!o.cameras.empty()) {
    // Refused before anything is loaded or written.
    const std::vector<CameraFrame> frames = SelectFrames(ReadCameraFile(o.cameras), o.frames, o.cameras);
    RenderSetup r = Setup(ws, o);
    RenderCameras(ws, o, frames, r);
    return;
  }
  RenderSetup r = Setup(ws, o);
  StagedDirectory staged(ws.RendersDir());
  std::vector<fs::path> outputs;  // what this stage writes, not what `render --cameras` added beside it
  {
    const json stills = RenderStills(o, r, staged.path());
    const std::string video = o.path_frames > 0 ? RenderCameraPath(o, r, staged.path()) : "";
    WriteFileAtomic(renders_layout::Stills(staged.path()), json{{"views", stills},
                                                        {"weights", r.weights.path},
                                                        {"splats", r.splats_path},
                                                        {"finetuned", r.weights.finetuned},
                                                        {"finetune_steps", r.weights.finetune_steps},
                                                        {"resolution", {r.scene.width(), r.scene.height()}},
                                                        {"render_scale", o.render_scale},
                                                        {"feature_scale", r.feature_scale},
                                                        {"feature_source", r.feature_source},
                                                        {"coarse_samples", r.config.render.coarse_samples},
                                                        {"fine_samples", r.config.render.fine_samples},
                                                        {"termination", o.termination},
                                                        {"surface_samples", o.surface_samples},
                                                        {"surface_context", o.surface_context},
                                                        {"mirror_average", o.mirror_average},
                                                        {"video", video},
                                                        {"path_frames", o.path_frames}}
                                                           .dump(2) +
                                                       "\n");
    for (const auto& entry : fs::directory_iterator(staged.path())) outputs.push_back(ws.RendersDir() / entry.path().filename());
    CarryCameraRenders(ws.RendersDir(), staged.path());
  }
  staged.Commit();
  std::map<std::string, std::string> inputs{{r.weights.path, r.weights.digest}};
  if (r.splats) inputs[r.splats_path] = r.splats_digest;
  const std::string digest = r.splats ? r.splats_digest : r.weights.digest;  // what the views were rendered from
  ws.WriteStage(StageName::kRender, DoneRecord(ws, RecordParams(RenderRecord::Of(o, digest)), inputs, outputs, start.timer));
  std::printf("render: wrote %s\n", ws.RendersDir().string().c_str());
}

}  // namespace sparsenvs
