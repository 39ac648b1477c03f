#include "pipeline/sfm.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/colmap_model.h"
#include "io/digest.h"
#include "io/exif.h"
#include "io/image_io.h"
#include "io/llff.h"
#include "pipeline/colmap_runner.h"
#include "pipeline/few_view_sfm.h"
#include "pipeline/photos.h"
#include "pipeline/stage.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;
namespace {

std::string Number(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.10g", v);
  return buffer;
}

// numpy.percentile's default: linear interpolation between the two nearest ranks.
double Percentile(std::vector<double> values, double percent) {
  std::sort(values.begin(), values.end());
  const double rank = percent / 100.0 * (values.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(rank)), hi = std::min(lo + 1, values.size() - 1);
  return values[lo] + (rank - lo) * (values[hi] - values[lo]);
}

// Depths of the model's points that project into the view's image.
std::vector<double> DepthsInFrustum(const ColmapModel& model, const SceneView& view) {
  std::vector<double> depths;
  for (const auto& [id, point] : model.points3d) {
    const Eigen::Vector3d x = view.cam_from_world * point.xyz;
    if (!(x.z() > 0)) continue;
    const Eigen::Vector2d pixel = view.camera.Project(x);
    if (pixel.x() >= 0 && pixel.x() < view.camera.width && pixel.y() >= 0 && pixel.y() < view.camera.height) depths.push_back(x.z());
  }
  return depths;
}

}  // namespace

void SfmOptions::Check() const {
  if (images.empty()) throw Error("missing --images");
  if (workspace.empty()) throw Error("missing --workspace");
  if (ColmapModelId(camera_model) < 0) throw Error(Msg() << "unknown --camera-model '" << camera_model << "'");
  if (focal_px < 0) throw Error("--focal-px must be positive (or 0 for the EXIF focal)");
  if (max_image_size < 64) throw Error("--max-image-size must be at least 64");
  if (mapper != "auto" && mapper != "colmap" && mapper != "own") throw Error(Msg() << "--mapper must be auto, colmap or own, not '" << mapper << "'");
  if (max_num_features < 100) throw Error("--max-num-features must be at least 100");
  if (init_min_tri_angle_deg <= 0 || init_min_num_inliers < 8) throw Error("need --init-min-tri-angle > 0 and --init-min-num-inliers >= 8");
}

SfmSummary RunSfm(const SfmOptions& o) {
  const StageTimer timer;
  const Workspace ws(o.workspace);
  CheckWorkspaceUsable(ws);
  const std::vector<fs::path> photos = ListImages(o.images);
  if (photos.size() < 2) throw Error(Msg() << o.images << ": holds " << photos.size() << " photo; sfm needs at least 2");
  // Refuse duplicates and mixed sizes before anything is written.
  std::map<std::string, fs::path> by_digest;
  std::optional<cv::Size> size;
  const std::map<std::string, std::string> inputs = PhotoDigests(photos);
  for (const fs::path& p : photos) {
    const std::string& digest = inputs.at(p.string());
    if (by_digest.count(digest)) throw Error(Msg() << p.string() << ": is identical to " << by_digest[digest].string() << "; remove one of them");
    by_digest[digest] = p;
    const cv::Size s = ReadImageSize(p);
    if (size && s != *size)
      throw Error(Msg() << p.string() << ": is " << s.width << "x" << s.height << " but " << photos.front().string() << " is "
                        << size->width << "x" << size->height << "; sfm shares one camera between photos of one size");
    size = s;
  }
  if (const auto previous = ws.ReadStage("sfm"); previous && previous->inputs != inputs && !o.force)
    throw Error(Msg() << o.workspace << ": holds an sfm run of other photos; use a new workspace or pass --force to replace it");
  if (ws.ReadStage("import") && !o.force)
    throw Error(Msg() << o.workspace << ": holds an imported scene; use a new workspace or pass --force to replace it");

  // The photos as used, downscaled with EXIF kept; staged, then swapped in.
  fs::create_directories(ws.root());
  const fs::path staged_images = MakeStagingDirectory(ws.ImagesDir());
  DownscaleOptions downscale;
  downscale.images = o.images;
  downscale.out = staged_images.string();
  downscale.max_size = o.max_image_size;
  const std::vector<fs::path> used = DownscalePhotos(downscale);
  const cv::Size used_size = ReadImageSize(used.front());

  SfmSummary summary;
  summary.images = static_cast<int>(photos.size());
  if (o.focal_px > 0) {
    summary.focal_px = o.focal_px;
    summary.focal_source = "user (--focal-px)";
  } else {
    const FocalEstimate exif = FocalFromExif(ReadExif(used.front()), used_size.width, used_size.height);
    if (exif.source != FocalSource::kNone) {
      summary.focal_px = exif.focal_px;
      summary.focal_source = std::string(ToString(exif.source)) + ": " + exif.explanation;
    } else {
      summary.focal_px = 1.2 * std::max(used_size.width, used_size.height);
      summary.focal_source = "guess 1.2 x longer side (" + exif.explanation + ")";
      std::fprintf(stderr, "sfm: notice: %s has no usable EXIF focal; guessing %.1f px (1.2 x the longer side)\n", used.front().c_str(),
                   summary.focal_px);
    }
  }

  // COLMAP into a staged colmap/ folder: the workspace's images and model change only when the
  // whole stage succeeds. A failed run's folder becomes colmap/ when there is no earlier model,
  // else colmap.failed/ (the earlier model stays), so that the logs it names can be read.
  const fs::path staged = MakeStagingDirectory(ws.ColmapDir());
  const fs::path sparse = staged / "sparse" / "0";
  auto log_path = [&](const std::string& step) { return staged / "logs" / (step + ".log"); };
  fs::create_directories(sparse.parent_path());
  const std::string db = (staged / "database.db").string(), images = staged_images.string();
  const double cx = 0.5 * used_size.width, cy = 0.5 * used_size.height;
  const int model_id = ColmapModelId(o.camera_model);
  std::vector<double> camera_params = {summary.focal_px};
  if (model_id == 1 || model_id == 4) camera_params.push_back(summary.focal_px);  // fx, fy
  camera_params.push_back(cx);
  camera_params.push_back(cy);
  camera_params.resize(ColmapModelNumParams(model_id), 0.0);  // distortion starts at zero
  std::string param_text;
  for (double p : camera_params) param_text += (param_text.empty() ? "" : ",") + Number(p);
  const std::string threads = std::to_string(std::max(1u, std::thread::hardware_concurrency()));
  const json params = {{"camera_model", o.camera_model}, {"focal_px", o.focal_px}, {"max_image_size", o.max_image_size},
                       {"max_num_features", o.max_num_features}, {"refine_focal", o.refine_focal},
                       {"init_min_tri_angle_deg", o.init_min_tri_angle_deg}, {"init_min_num_inliers", o.init_min_num_inliers},
                       {"mapper", o.mapper}};
  const bool has_model = [&] {
    const auto previous = ws.ReadStage("sfm");
    return previous && previous->status == "done";
  }();
  const fs::path failed_dir = has_model ? ws.root() / "colmap.failed" : ws.ColmapDir();
  auto fail = [&](std::string message) {
    std::error_code ignored;
    fs::remove_all(sparse, ignored);
    fs::remove_all(staged_images, ignored);
    ReplaceDirectory(staged, failed_dir);
    for (size_t at; (at = message.find(staged.string())) != std::string::npos;) message.replace(at, staged.string().size(), failed_dir.string());
    if (!has_model) {
      StageRecord record = DoneRecord(ws, params, inputs, {}, timer);
      record.status = "failed";
      record.message = message;
      ws.WriteStage("sfm", record);
    }
    throw Error(message);
  };
  json steps = json::object();
  auto run = [&](const std::string& step, const std::vector<std::string>& flags) {
    const ProcessResult r = RunColmap(step, flags, log_path(step));
    steps[step] = {{"exit_status", r.exit_status}, {"seconds", r.seconds}};
  };
  try {
    run("feature_extractor", {"--database_path", db, "--image_path", images, "--ImageReader.single_camera", "1", "--ImageReader.camera_model",
                              o.camera_model, "--ImageReader.camera_params", param_text, "--SiftExtraction.use_gpu", "0",
                              "--SiftExtraction.num_threads", threads, "--SiftExtraction.max_image_size", std::to_string(o.max_image_size),
                              "--SiftExtraction.max_num_features", std::to_string(o.max_num_features)});
    run("exhaustive_matcher", {"--database_path", db, "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads", threads,
                               "--SiftMatching.guided_matching", "1"});
  } catch (const Error& e) {
    fail(e.what());
  }
  std::string colmap_outcome;
  if (o.mapper != "own") {
    const std::string refine = o.refine_focal ? "1" : "0";
    try {
      run("mapper", {"--database_path", db, "--image_path", images, "--output_path", sparse.parent_path().string(),
                     "--Mapper.init_min_num_inliers", std::to_string(o.init_min_num_inliers), "--Mapper.init_min_tri_angle",
                     Number(o.init_min_tri_angle_deg), "--Mapper.abs_pose_min_num_inliers", "15", "--Mapper.min_num_matches", "15",
                     "--Mapper.ba_refine_focal_length", refine, "--Mapper.ba_refine_extra_params", refine, "--Mapper.ba_refine_principal_point",
                     "0", "--Mapper.multiple_models", "0", "--Mapper.num_threads", threads});
      summary.registered = fs::exists(sparse / "cameras.bin") ? static_cast<int>(ReadColmapModel(sparse).images.size()) : 0;
      colmap_outcome = "colmap mapper registered " + std::to_string(summary.registered) + "/" + std::to_string(summary.images) + " photos";
    } catch (const Error& e) {
      if (o.mapper == "colmap") fail(e.what());
      colmap_outcome = "colmap mapper failed";
    }
    if (summary.registered < summary.images && o.mapper == "colmap")
      fail(colmap_outcome + "; see " + log_path("mapper").string() + " (--mapper auto tries the few-view solver)");
  }
  summary.mapper = "colmap";
  if (summary.registered < summary.images) {
    // Our own few-view solver on COLMAP's matches, written as sparse/0 in COLMAP's format.
    if (!colmap_outcome.empty()) std::fprintf(stderr, "sfm: %s; trying the few-view solver on its matches\n", colmap_outcome.c_str());
    const StageTimer solve_timer;
    FewViewSfmOptions few;
    few.refine_focal = o.refine_focal;
    const FewViewSfmResult solved = SolveFewViews(ReadMatchDatabase(db), few);
    steps["few_view_solver"] = {{"registered", solved.model.images.size()}, {"seconds", solve_timer.Seconds()}};
    std::string unplaced;
    for (const std::string& u : solved.unregistered) unplaced += (unplaced.empty() ? "" : "; ") + u;
    if (solved.model.images.size() < static_cast<size_t>(summary.images))
      fail((colmap_outcome.empty() ? "" : colmap_outcome + " (see " + log_path("mapper").string() + "); ") + "the few-view solver placed " +
           std::to_string(solved.model.images.size()) + "/" + std::to_string(summary.images) + " photos: " + unplaced);
    std::error_code ignored;
    fs::remove_all(sparse, ignored);
    fs::create_directories(sparse);
    WriteColmapModelBinary(solved.model, sparse);
    summary.mapper = "few-view solver";
  }
  const ColmapModel model = ReadColmapModel(sparse);
  summary.registered = static_cast<int>(model.images.size());
  summary.points = static_cast<int>(model.points3d.size());
  for (const auto& [id, p] : model.points3d) {
    summary.mean_reprojection_error_px += p.error / model.points3d.size();
    summary.mean_track_length += static_cast<double>(p.track.size()) / model.points3d.size();
  }
  ReplaceDirectory(staged_images, ws.ImagesDir());
  ReplaceDirectory(staged, ws.ColmapDir());
  std::error_code ignored;
  fs::remove_all(ws.root() / "colmap.failed", ignored);
  summary.seconds = timer.Seconds();
  StageRecord record = DoneRecord(ws, params, inputs, {ws.ImagesDir(), ws.SparseDir()}, timer);
  record.versions["colmap"] = ColmapVersion();
  record.message = "focal prior " + Number(summary.focal_px) + " px from " + summary.focal_source + "; registered " +
                   std::to_string(summary.registered) + "/" + std::to_string(summary.images) + " by the " + summary.mapper +
                   (colmap_outcome.empty() || summary.mapper == "colmap" ? "" : " (" + colmap_outcome + ")") + "; steps " + steps.dump();
  ws.WriteStage("sfm", record);
  return summary;
}

void RegisterOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (images.empty()) throw Error("missing --images");
}

std::vector<std::string> RegisterPhotos(const RegisterOptions& o) {
  const StageTimer timer;
  const Workspace ws(o.workspace);
  const auto sfm = ws.ReadStage("sfm");
  if (!sfm || sfm->status != "done" || !fs::exists(ws.SparseDir() / "cameras.bin"))
    throw Error(Msg() << o.workspace << ": no sfm model to register into; run `sparsenvs sfm` first");
  const ColmapModel before = ReadColmapModel(ws.SparseDir());
  const ColmapCamera& camera = before.cameras.begin()->second;
  std::set<std::string> existing;
  for (const auto& [id, image] : before.images) existing.insert(image.name);
  const std::vector<fs::path> photos = ListImages(o.images);
  for (const fs::path& p : photos)
    if (existing.count(p.filename().string()))
      throw Error(Msg() << p.string() << ": a photo of this name is already in the model; rename it");
  const std::map<std::string, std::string> inputs = PhotoDigests(photos);
  // The new photos at the size the model's camera has, EXIF kept; staged, checked, then moved in.
  const fs::path staged = MakeStagingDirectory(ws.ImagesDir());
  std::vector<std::string> names;
  try {
    DownscaleOptions downscale;
    downscale.images = o.images;
    downscale.out = staged.string();
    downscale.max_size = sfm->params.value("max_image_size", 1600);
    for (const fs::path& p : DownscalePhotos(downscale)) {
      const cv::Size s = ReadImageSize(p);
      if (static_cast<uint64_t>(s.width) != camera.width || static_cast<uint64_t>(s.height) != camera.height)
        throw Error(Msg() << p.filename().string() << ": is " << s.width << "x" << s.height << " as used, but the model's camera is "
                          << camera.width << "x" << camera.height << "; register photos from the same camera");
      names.push_back(p.filename().string());
    }
  } catch (...) {
    std::error_code ec;
    fs::remove_all(staged, ec);
    throw;
  }
  for (const std::string& name : names) fs::rename(staged / name, ws.ImagePath(name));
  fs::remove_all(staged);
  std::string list;
  for (const std::string& name : names) list += name + "\n";
  const fs::path list_path = ws.ColmapDir() / "register_list.txt";
  WriteFileAtomic(list_path, list);

  const std::string db = ws.ColmapDatabasePath().string(), threads = std::to_string(std::max(1u, std::thread::hardware_concurrency()));
  RunColmap("feature_extractor", {"--database_path", db, "--image_path", ws.ImagesDir().string(), "--image_list_path", list_path.string(),
                                  "--ImageReader.existing_camera_id", std::to_string(camera.camera_id), "--SiftExtraction.use_gpu", "0",
                                  "--SiftExtraction.num_threads", threads},
            ws.ColmapLogPath("register_feature_extractor"));
  RunColmap("exhaustive_matcher", {"--database_path", db, "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads", threads,
                                   "--SiftMatching.guided_matching", "1"},
            ws.ColmapLogPath("register_exhaustive_matcher"));
  const fs::path registered = ws.ColmapDir() / "sparse" / "registered";
  fs::create_directories(registered);
  RunColmap("image_registrator", {"--database_path", db, "--input_path", ws.SparseDir().string(), "--output_path", registered.string(),
                                  "--Mapper.abs_pose_min_num_inliers", "15", "--Mapper.num_threads", threads},
            ws.ColmapLogPath("image_registrator"));
  const ColmapModel after = ReadColmapModel(registered);
  std::set<std::string> registered_names;
  for (const auto& [id, image] : after.images) registered_names.insert(image.name);
  for (const std::string& name : names)
    if (!registered_names.count(name))
      throw Error(Msg() << name << ": colmap image_registrator could not register it; see " << ws.ColmapLogPath("image_registrator").string());
  // The registrator moves nothing that was there; the registered model replaces the sfm one.
  ReplaceDirectory(registered, ws.SparseDir());
  StageRecord record = DoneRecord(ws, json::object(), inputs, {ws.ImagesDir(), ws.SparseDir()}, timer);
  record.message = "registered as test views: " + list;
  record.params["names"] = names;
  ws.WriteStage("register", record);
  return names;
}

void NormalizeOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
}

Scene Normalize(const NormalizeOptions& o) {
  const StageTimer timer;
  const Workspace ws(o.workspace);
  if (!fs::exists(ws.SparseDir() / "cameras.bin") && !fs::exists(ws.SparseDir() / "cameras.txt"))
    throw Error(Msg() << o.workspace << ": no COLMAP model (colmap/sparse/0); run `sparsenvs sfm` first");
  const ColmapModel model = ReadColmapModel(ws.SparseDir());
  std::set<std::string> registered;  // held-out photos, registered into the fixed model
  if (const auto reg = ws.ReadStage("register"))
    for (const std::string& name : reg->params.value("names", std::vector<std::string>{})) registered.insert(name);
  Scene scene;
  for (const auto& [id, image] : model.images) {
    SceneView view;
    view.name = image.name;
    view.camera = view.source_camera = CameraFromColmap(model.cameras.at(image.camera_id));
    view.cam_from_world = RigidFromColmap(image.qvec, image.tvec);
    std::vector<double> depths;
    for (uint64_t pid : image.point3d_ids)
      if (pid != kInvalidPoint3DId) depths.push_back((view.cam_from_world * model.points3d.at(pid).xyz).z());
    if (depths.size() < 2) throw Error(Msg() << ws.SparseDir().string() << ": image " << image.name << " sees fewer than 2 points");
    view.near = Percentile(depths, 0.1);
    view.far = Percentile(depths, 99.9);
    if (registered.count(image.name)) {
      view.split = "test";
      // A registered photo observes only the points it matched, which can leave out the far ones
      // in its frustum: a far bound short of the background squeezes it onto the far plane. The
      // points in its frustum may widen the far bound; the near one stays its own, as a bound
      // too near costs the samples where inverse-depth sampling puts them most densely.
      const std::vector<double> in_frustum = DepthsInFrustum(model, view);
      if (in_frustum.size() >= 2) view.far = std::max(view.far, Percentile(in_frustum, 99.9));
    }
    if (!(view.near > 0)) view.near = 0.01 * view.far;  // points behind the camera: keep a positive bound
    scene.views.push_back(view);
  }
  std::sort(scene.views.begin(), scene.views.end(), [](const SceneView& a, const SceneView& b) { return a.name < b.name; });

  // Recentre on the average camera and rescale, as LLFF's loader does (bd_factor 0.75).
  Eigen::Vector3d centre = Eigen::Vector3d::Zero(), forward = Eigen::Vector3d::Zero(), down = Eigen::Vector3d::Zero();
  double min_near = INFINITY;
  const std::vector<const SceneView*> sources = scene.Split("train");
  for (const SceneView* source : sources) {
    const SceneView& v = *source;
    centre += v.cam_from_world.centre / sources.size();
    forward += v.cam_from_world.rotation.row(2).transpose();
    down += v.cam_from_world.rotation.row(1).transpose();
    min_near = std::min(min_near, v.near);
  }
  const Eigen::Vector3d z = forward.normalized(), x = down.cross(z).normalized(), y = z.cross(x);
  Eigen::Matrix3d average_from_world;  // rows: the average camera's right, down, forward
  average_from_world.row(0) = x.transpose();
  average_from_world.row(1) = y.transpose();
  average_from_world.row(2) = z.transpose();
  const double scale = 1.0 / (0.75 * min_near);
  for (SceneView& v : scene.views) {
    v.cam_from_world.rotation = v.cam_from_world.rotation * average_from_world.transpose();
    v.cam_from_world.centre = scale * (average_from_world * (v.cam_from_world.centre - centre));
    v.near *= scale;
    v.far *= scale;
  }
  scene.kind = ClassifySceneKind(scene.views);
  ValidateScene(scene, ws.SparseDir().string());

  Eigen::Matrix4d scene_from_colmap = Eigen::Matrix4d::Identity();
  scene_from_colmap.topLeftCorner<3, 3>() = scale * average_from_world;
  scene_from_colmap.topRightCorner<3, 1>() = -scale * (average_from_world * centre);
  json matrix = json::array();
  for (int r = 0; r < 4; ++r) matrix.push_back({scene_from_colmap(r, 0), scene_from_colmap(r, 1), scene_from_colmap(r, 2), scene_from_colmap(r, 3)});
  json views = {{"train", json::array()}, {"val", json::array()}, {"test", json::array()}};
  for (const SceneView& v : scene.views) views[v.split].push_back(v.name);

  // imgs2poses writes COLMAP's focal and drops radial distortion; so do we (cameras.json keeps it).
  Scene pinhole = scene;
  bool dropped_distortion = false;
  for (SceneView& v : pinhole.views) {
    dropped_distortion = dropped_distortion || v.source_camera.has_distortion();
    v.source_camera.distortion = {0, 0, 0, 0};
  }
  std::vector<LlffRow> rows;  // may refuse the camera: before anything is staged
  try {
    rows = PosesBoundsFromScene(pinhole);
  } catch (const Error& e) {
    throw Error(Msg() << ws.SparseDir().string() << ": " << e.what());
  }
  const fs::path staged = MakeStagingDirectory(ws.SceneDir());
  WriteSceneJson(scene, staged / ws.CamerasPath().filename());
  WritePosesBounds(rows, staged / ws.PosesBoundsPath().filename());
  WriteFileAtomic(staged / ws.ViewsPath().filename(), views.dump(1) + "\n");
  WriteFileAtomic(staged / ws.NormalizationPath().filename(),
                  json{{"format", "sparsenvs-normalization"}, {"version", 1}, {"scene_from_colmap", matrix}, {"scale", scale},
                       {"note", "x_scene = scale * R_avg * (x_colmap - c_avg): recentred on the average camera, min near = 1/0.75"}}
                          .dump(1) + "\n");
  ReplaceDirectory(staged, ws.SceneDir());
  StageRecord record = DoneRecord(ws, json::object(), {{ws.Relative(ws.SparseDir()), DigestDirectory(ws.SparseDir())}}, {ws.SceneDir()}, timer);
  if (dropped_distortion) record.message = "poses_bounds.npy leaves out the lens distortion (as imgs2poses does); cameras.json keeps it";
  ws.WriteStage("normalize", record);
  return scene;
}

}  // namespace sparsenvs
