#include "pipeline/novel_views.h"

#include <torch/script.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/digest.h"
#include "io/gif.h"
#include "io/image_io.h"
#include "io/scene.h"
#include "io/workspace.h"
#include "pipeline/checkpoint.h"
#include "pipeline/colmap_runner.h"
#include "pipeline/metrics.h"
#include "pipeline/photos.h"
#include "pipeline/plot.h"
#include "pipeline/protocol.h"
#include "pipeline/render_image.h"
#include "pipeline/sfm.h"
#include "pipeline/stage.h"
#include "pipeline/train.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;
namespace {

fs::path FeaturesPath(const Workspace& ws) { return ws.ModelDir() / "features.ckpt"; }
fs::path FinetuneDir(const Workspace& ws) { return ws.ModelDir() / "finetune"; }
fs::path StillsPath(const Workspace& ws) { return ws.RendersDir() / "stills.json"; }

// The stage's record when it is done; otherwise an error naming the command that produces it.
StageRecord RequireStage(const Workspace& ws, const std::string& stage, const std::string& needed_by) {
  const std::optional<StageRecord> record = ws.ReadStage(stage);
  if (!record || record->status != "done")
    throw Error(Msg() << ws.root().string() << ": " << needed_by << " needs the " << stage << " stage; run `sparsenvs " << stage
                      << " --workspace " << ws.root().string() << "` first");
  return *record;
}

// The workspace's scene at the network's working resolution (undistorted, longest side `resolution`);
// with `only`, just those views (indices into the full list, in that order), so that no other photo
// is decoded.
TrainingScene WorkspaceScene(const Workspace& ws, int resolution, const std::vector<int>* only = nullptr) {
  ws.RequireScene();
  Scene scene = ReadSceneJson(ws.CamerasPath());
  if (only) {
    std::vector<SceneView> kept;
    for (int i : *only) kept.push_back(scene.views.at(i));
    scene.views = std::move(kept);
  }
  for (SceneView& v : scene.views) v.source_image = ws.ImagePath(v.name);
  return MakeTrainingScene(scene, ws.root().filename().string(), resolution);
}

std::vector<int> ViewsOfSplit(const TrainingScene& scene, const std::string& split) {
  std::vector<int> out;
  for (size_t i = 0; i < scene.views.size(); ++i)
    if (scene.views[i].split == split) out.push_back(static_cast<int>(i));
  return out;
}

struct Weights {
  std::string path, digest;
  bool finetuned = false;
  int finetune_steps = 0;
};

// The weights infer encoded with: the absolute path it recorded (a record from before that field:
// the path as given, which the default's may still be found from).
std::string InferWeights(const StageRecord& infer) {
  return LocateWeights(infer.params.value("weights_path", infer.params.at("checkpoint").get<std::string>()));
}

// The weights later stages use: the fine-tuned ones once finetune is done, else infer's.
Weights ActiveWeights(const Workspace& ws, const std::string& needed_by) {
  const StageRecord infer = RequireStage(ws, "infer", needed_by);
  Weights w;
  const std::optional<StageRecord> finetune = ws.ReadStage("finetune");
  const fs::path tuned = FinetuneDir(ws) / "latest.ckpt";
  if (finetune && finetune->status == "done" && fs::exists(tuned)) {
    w.path = tuned.string();
    w.finetuned = true;
    w.finetune_steps = finetune->params.value("steps", 0);
  } else {
    w.path = InferWeights(infer);
  }
  if (!fs::exists(w.path)) throw Error(Msg() << w.path << ": weights not found (recorded by the infer stage); rerun `sparsenvs infer`");
  w.digest = DigestFile(w.path);
  return w;
}

bool Interactive() { return isatty(fileno(stdout)); }

// A progress display: a rewritten line on a terminal, a line per quarter in a log.
std::function<void(double)> Progress(const std::string& label) {
  auto last = std::make_shared<int>(-1);
  return [label, last](double fraction) {
    if (Interactive()) {
      const int width = 30, filled = static_cast<int>(fraction * width);
      std::printf("\r%s [%s%s] %3.0f%%", label.c_str(), std::string(filled, '#').c_str(), std::string(width - filled, ' ').c_str(),
                  100 * fraction);
      if (fraction >= 1) std::printf("\r%s\r", std::string(label.size() + width + 8, ' ').c_str());
    } else if (static_cast<int>(fraction * 4) > *last) {
      *last = static_cast<int>(fraction * 4);
      std::printf("%s %3.0f%%\n", label.c_str(), 100 * fraction);
    }
    std::fflush(stdout);
  };
}

}  // namespace

std::vector<Rigid3> CameraPath(const TrainingScene& scene, const std::vector<int>& views, int frames) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero(), forward = Eigen::Vector3d::Zero(), up = Eigen::Vector3d::Zero();
  double near = 1e300, far = 0;
  for (int i : views) {
    const TrainingView& v = scene.views[i];
    mean += v.cam_from_world.centre / views.size();
    forward += v.cam_from_world.ViewDirection();
    up -= v.cam_from_world.rotation.row(1).transpose();
    near = std::min(near, v.near);
    far = std::max(far, v.far);
  }
  std::vector<Rigid3> path;
  if (scene.kind == SceneKind::kForwardFacing) {
    forward.normalize();
    up = (up - up.dot(forward) * forward).normalized();
    const Rigid3 average = LookAt(mean, mean + forward, up);
    Eigen::Vector3d radii;
    for (int axis = 0; axis < 3; ++axis) {
      std::vector<double> offsets;
      for (int i : views) offsets.push_back(std::abs((average * scene.views[i].cam_from_world.centre)[axis]));
      std::sort(offsets.begin(), offsets.end());
      radii[axis] = std::max(offsets[std::min<size_t>(offsets.size() - 1, static_cast<size_t>(0.9 * offsets.size()))], 1e-3 * near);
    }
    const double close = 0.9 * near, infinity = 5 * far, dt = 0.75;
    const double focus = 1 / ((1 - dt) / close + dt / infinity);
    const Eigen::Vector3d target = mean + focus * forward;
    for (int f = 0; f < frames; ++f) {
      const double t = 2 * M_PI * 2 * f / frames;  // two turns, as LLFF's render_path_spiral
      const Eigen::Vector3d offset(std::cos(t) * radii[0], std::sin(t) * radii[1], std::sin(0.5 * t) * radii[2]);
      path.push_back(LookAt(mean + average.rotation.transpose() * offset, target, up));
    }
  } else {
    up.normalize();  // around an object the viewing directions cancel out: only "up" is averaged
    // Centre: the point closest to every optical axis (least squares).
    Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    for (int i : views) {
      const Eigen::Vector3d d = scene.views[i].cam_from_world.ViewDirection(), c = scene.views[i].cam_from_world.centre;
      const Eigen::Matrix3d p = Eigen::Matrix3d::Identity() - d * d.transpose();
      a += p;
      b += p * c;
    }
    const Eigen::Vector3d centre = a.fullPivLu().isInvertible() ? Eigen::Vector3d(a.fullPivLu().solve(b)) : Eigen::Vector3d(mean + forward.normalized());
    double radius = 0, height = 0;
    for (int i : views) {
      const Eigen::Vector3d offset = scene.views[i].cam_from_world.centre - centre;
      height += offset.dot(up) / views.size();
      radius += (offset - offset.dot(up) * up).norm() / views.size();
    }
    const Eigen::Vector3d start = ((mean - centre) - (mean - centre).dot(up) * up).normalized();
    const Eigen::Vector3d side = up.cross(start);
    for (int f = 0; f < frames; ++f) {
      const double t = 2 * M_PI * f / frames;
      const Eigen::Vector3d c = centre + height * up + radius * (std::cos(t) * start + std::sin(t) * side);
      path.push_back(LookAt(c, centre, up));
    }
  }
  return path;
}

namespace {

std::string Stem(const std::string& name) { return fs::path(name).stem().string(); }

cv::Mat ErrorMap(const cv::Mat& render, const cv::Mat& truth) {
  cv::Mat diff, grey(render.size(), CV_8U);
  cv::absdiff(render, truth, diff);
  diff.forEach<cv::Vec3f>([&](const cv::Vec3f& d, const int* pos) {
    grey.at<uint8_t>(pos[0], pos[1]) = static_cast<uint8_t>(std::clamp((d[0] + d[1] + d[2]) / 3 * 4 * 255, 0.0f, 255.0f));
  });
  cv::Mat bgr, rgb;
  cv::applyColorMap(grey, bgr, cv::COLORMAP_INFERNO);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  rgb.convertTo(rgb, CV_32FC3, 1.0 / 255);
  return rgb;
}

std::string HtmlEscape(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '<') out += "&lt;";
    else if (c == '>') out += "&gt;";
    else if (c == '&') out += "&amp;";
    else if (c == '"') out += "&quot;";
    else out += c;
  }
  return out;
}

}  // namespace

// ---- infer

namespace {
// The source views' feature maps at `feature_scale` times the working resolution, as infer computes
// them and render recomputes them when infer's are stale. Enlarged (feature_scale > 1) with
// feature_source "photos", the photos are read again at that size, so the feature net sees their
// own detail (a photo smaller than that is enlarged the rest of the way); with "working", the
// working images are enlarged.
std::map<int, torch::Tensor> EncodeWorkspaceSources(Network& network, const Workspace& ws, const TrainingScene& scene,
                                                    const std::vector<int>& sources, double feature_scale, const std::string& feature_source,
                                                    bool mirrored = false) {
  auto encode = [&](const TrainingView& v, double scale) { return EncodeView(network, mirrored ? MirroredView(v) : v, scale); };
  std::optional<TrainingScene> detail;  // the sources' photos only, detail->views[k] for sources[k]
  if (feature_scale > 1 && feature_source == "photos")
    detail = WorkspaceScene(ws, static_cast<int>(std::lround(std::max(scene.width(), scene.height()) * feature_scale)), &sources);
  std::map<int, torch::Tensor> out;
  for (size_t k = 0; k < sources.size(); ++k) {
    const int i = sources[k];
    if (!detail) {
      out[i] = encode(scene.views[i], feature_scale);
      continue;
    }
    const TrainingView& v = detail->views[k];
    out[i] = encode(v, std::lround(scene.views[i].camera.width * feature_scale) / static_cast<double>(v.camera.width));
  }
  return out;
}
}  // namespace

void InferOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (checkpoint.empty()) throw Error("missing --checkpoint");
  if (resolution < 32) throw Error("--resolution must be at least 32");
  if (!(feature_scale > 0 && feature_scale <= 4)) throw Error("--feature-scale must be in (0, 4]");
  if (feature_source != "photos" && feature_source != "working")
    throw Error(Msg() << "--feature-source must be photos or working, not '" << feature_source << "'");
}

void Infer(const InferOptions& o) {
  const StageTimer timer;
  const Workspace ws(o.workspace);
  CheckWorkspaceUsable(ws);
  const std::string weights = LocateWeights(o.checkpoint);
  if (!fs::exists(weights)) throw Error(Msg() << o.checkpoint << ": weights not found");
  const Checkpoint checkpoint = LoadCheckpoint(weights);
  Network network = NetworkFromCheckpoint(checkpoint, weights);
  network->eval();
  const TrainingScene scene = WorkspaceScene(ws, o.resolution);
  const std::vector<int> sources = ViewsOfSplit(scene, "train");
  if (sources.size() < 2)
    throw Error(Msg() << ws.CamerasPath().string() << ": has " << sources.size() << " source view; infer needs at least 2");
  const std::string digest = DigestFile(weights);
  Checkpoint features;
  features.config = checkpoint.config;
  for (const auto& [i, map] : EncodeWorkspaceSources(network, ws, scene, sources, o.feature_scale, o.feature_source))
    features.tensors["features/" + scene.views[i].name] = map;
  const json params = {{"checkpoint", o.checkpoint}, {"resolution", o.resolution}, {"feature_scale", o.feature_scale},
                       {"feature_source", o.feature_source}};
  features.meta = params;
  features.meta["weights_digest"] = digest;
  features.meta["size"] = {scene.width(), scene.height()};
  fs::create_directories(ws.ModelDir());
  SaveCheckpoint(features, FeaturesPath(ws));
  // The path as given is the option `run` compares; later stages load the weights from weights_path.
  json recorded = params;
  recorded["weights_path"] = weights;
  ws.WriteStage("infer", DoneRecord(ws, recorded, {{o.checkpoint, digest}}, {FeaturesPath(ws)}, timer));
  const torch::Tensor& first = features.tensors.begin()->second;
  std::printf("infer: %zu source feature maps of %lldx%lld (images %dx%d, feature scale %g from the %s images) from %s (%s) -> %s\n",
              sources.size(), static_cast<long long>(first.size(2)), static_cast<long long>(first.size(1)), scene.width(), scene.height(),
              o.feature_scale, o.feature_scale > 1 && o.feature_source == "photos" ? "photos'" : "working", o.checkpoint.c_str(),
              WeightsProvenance(checkpoint).c_str(), ws.Relative(FeaturesPath(ws)).c_str());
}

// ---- finetune

void FinetuneOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (steps < 1) throw Error("--steps must be at least 1");
  if (batch_rays < 1 || !(lr > 0)) throw Error("--batch-rays and --lr must be positive");
  if (checkpoint_every < 10 || checkpoint_every % 10) throw Error("--checkpoint-every must be a positive multiple of 10");
  if (step_threads < 0) throw Error("--step-threads must not be negative (0: LibTorch's thread count)");
}

void Finetune(const FinetuneOptions& o) {
  const StageTimer timer;
  const Workspace ws(o.workspace);
  CheckWorkspaceUsable(ws);
  const StageRecord infer = RequireStage(ws, "infer", "finetune");
  const std::string base = InferWeights(infer);
  TrainingScene all = WorkspaceScene(ws, infer.params.value("resolution", 504));
  TrainingScene scene;
  scene.name = all.name;
  scene.kind = all.kind;
  for (TrainingView& v : all.views)
    if (v.split == "train") scene.views.push_back(std::move(v));  // held-out photos are never trained on
  if (scene.views.size() < 2)
    throw Error(Msg() << ws.CamerasPath().string() << ": has " << scene.views.size()
                      << " usable source view; finetune needs at least 2 (each view is the target of the others)");
  // Each view is the target of the others: with three views or fewer a step fuses fewer sources than
  // render's three, and adapting view fusion or density to that fusion lowered the held-out views
  // (by up to 4 dB on beer), where the colour head alone did not (README, "Fine-tuning on three
  // views"). So on such scenes only the colour head learns unless --learn says otherwise.
  const bool few = scene.views.size() <= 3;
  const std::string learn = o.learn == "all" ? "" : !o.learn.empty() ? o.learn : few ? kColourHead : "";
  if (few)
    std::fprintf(stderr,
                 "finetune: notice: with %zu views each target is drawn from the other %zu, render draws from 3; %s (README, "
                 "\"Fine-tuning on three views\")\n",
                 scene.views.size(), scene.views.size() - 1,
                 learn == kColourHead ? "only the colour head learns (--learn all: every module, which lowered held-out views here)"
                                      : "fine-tunes of more than the colour head lowered held-out views here");
  if (!learn.empty()) {  // a misspelt module is refused before an earlier run is replaced
    Network probe(LoadCheckpoint(base).config);
    LearnOnly(probe, learn);
  }
  // A run with other settings or other base weights is not continued but replaced.
  const fs::path dir = FinetuneDir(ws);
  json settings = {{"base_digest", DigestFile(base)}, {"lr", o.lr}, {"batch_rays", o.batch_rays}, {"seed", o.seed},
                   {"views", scene.views.size()}};
  json params = {{"steps", o.steps}, {"lr", o.lr}, {"batch_rays", o.batch_rays}, {"seed", o.seed}, {"base", base}};
  if (o.freeze_features) settings["freeze_features"] = params["freeze_features"] = true;  // absent: a run from before the option
  if (o.adam_from_base) settings["adam_from_base"] = params["adam_from_base"] = true;
  if (!learn.empty()) settings["learn"] = params["learn"] = learn;
  // The sources are encoded as infer and render encode them (absent at 1: runs from before the option).
  const double feature_scale = infer.params.value("feature_scale", 1.0);
  if (feature_scale != 1) settings["feature_scale"] = params["feature_scale"] = feature_scale;
  const fs::path settings_path = dir / "settings.json";
  if (fs::exists(settings_path) && json::parse(ReadFile(settings_path), nullptr, false) != settings) {
    std::printf("finetune: settings or base weights changed; starting over\n");
    fs::remove_all(dir);
  }
  fs::create_directories(dir);
  WriteFileAtomic(settings_path, settings.dump(2) + "\n");

  TrainOptions t;
  t.out = dir.string();
  t.steps = o.steps;
  t.resume = fs::exists(dir / "latest.ckpt");
  t.batch_rays = o.batch_rays;
  t.lr = o.lr;
  t.lr_end = o.lr / 10;
  t.lr_decay_steps = o.steps;
  t.min_views = t.max_views = std::min<int>(4, static_cast<int>(scene.views.size()) - 1);
  t.max_image_size = infer.params.value("resolution", 504);
  t.log_every = 10;
  t.checkpoint_every = o.checkpoint_every;
  t.validate_every = 1 << 30;
  t.seed = o.seed;
  t.init_checkpoint = base;
  t.freeze_features = o.freeze_features;
  t.init_adam = o.adam_from_base;
  t.learn = learn;
  t.feature_scale = feature_scale;
  t.step_threads = o.step_threads;
  const TrainSummary summary = TrainOnScenes(t, {scene}, {});
  if (summary.last_step < o.steps)
    throw Error(Msg() << "finetune stopped at step " << summary.last_step << " of " << o.steps << "; rerun it to continue");
  ws.WriteStage("finetune", DoneRecord(ws, params,
                                       {{base, settings["base_digest"]}}, {dir / "latest.ckpt"}, timer));
  std::printf("finetune: %d steps on %zu views (last logged PSNR %.2f dB) -> %s\n", summary.last_step, scene.views.size(), summary.last_psnr,
              ws.Relative(dir / "latest.ckpt").c_str());
}

// ---- render

namespace {
void CheckVideoFormat(const std::string& video) {
  if (video != "auto" && video != "mp4" && video != "gif") throw Error(Msg() << "--video must be auto, mp4 or gif, not '" << video << "'");
}
}  // namespace

void RenderStageOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (!(render_scale > 0 && render_scale <= 1)) throw Error("--render-scale must be in (0, 1]");
  if (termination < 0 || termination >= 1) throw Error("--termination must be in [0, 1)");
  if (path_frames < 0 || path_size < 16 || chunk_rays < 1) throw Error("--path-frames >= 0, --path-size >= 16 and --chunk-rays >= 1");
  CheckVideoFormat(video);
}

namespace {
// What the render stage records: an option that changes the output reruns it. mirror_average is
// recorded only when set, so that renders from before the option stay up to date.
json RenderParams(const RenderStageOptions& o, const std::string& weights_digest) {
  json p = {{"weights_digest", weights_digest}, {"render_scale", o.render_scale}, {"termination", o.termination},
            {"coarse_samples", o.coarse_samples}, {"fine_samples", o.fine_samples}, {"path_frames", o.path_frames},
            {"path_size", o.path_size}, {"video", o.video}};
  if (o.mirror_average) p["mirror_average"] = true;
  return p;
}
}  // namespace

void RenderStage(const RenderStageOptions& o) {
  const StageTimer timer;
  const Workspace ws(o.workspace);
  CheckWorkspaceUsable(ws);
  const Weights weights = ActiveWeights(ws, "render");
  const StageRecord infer = *ws.ReadStage("infer");
  const Checkpoint checkpoint = LoadCheckpoint(weights.path);
  Network network = NetworkFromCheckpoint(checkpoint, weights.path);
  network->eval();
  const TrainingScene scene = WorkspaceScene(ws, infer.params.value("resolution", 504));
  const std::vector<int> train = ViewsOfSplit(scene, "train"), test = ViewsOfSplit(scene, "test");
  if (train.size() < 2) throw Error(Msg() << ws.CamerasPath().string() << ": render needs at least 2 source views");

  // The sources encoded as infer encoded them: its feature maps, or (other weights since, e.g.
  // fine-tuned ones, or a removed file) the same encoding again.
  const double feature_scale = infer.params.value("feature_scale", 1.0);
  const std::string feature_source = infer.params.value("feature_source", "working");
  FeatureCache cache;
  std::map<int, torch::Tensor> maps;
  if (fs::exists(FeaturesPath(ws))) {
    const Checkpoint features = LoadCheckpoint(FeaturesPath(ws));
    if (features.meta.value("weights_digest", "") == weights.digest && features.meta.value("feature_scale", 1.0) == feature_scale &&
        features.meta.value("feature_source", "working") == feature_source)
      for (int i : train)
        if (auto it = features.tensors.find("features/" + scene.views[i].name); it != features.tensors.end()) maps[i] = it->second;
  }
  if (maps.size() != train.size()) maps = EncodeWorkspaceSources(network, ws, scene, train, feature_scale, feature_source);
  for (const auto& [i, map] : maps) cache.Put(i, feature_scale, map);
  // The mirror's sources, encoded from the same images (photos or working ones) reflected.
  TrainingScene mirror;
  if (o.mirror_average) {
    for (const auto& [i, map] : EncodeWorkspaceSources(network, ws, scene, train, feature_scale, feature_source, true))
      cache.Put(i, feature_scale, map, true);
    mirror = scene;
    for (int i : train) mirror.views[i] = MirroredView(scene.views[i]);
  }
  ProtocolConfig config;
  config.render.coarse_samples = o.coarse_samples > 0 ? o.coarse_samples : checkpoint.config.coarse_samples;
  config.render.fine_samples = o.fine_samples >= 0 ? o.fine_samples : checkpoint.config.fine_samples;
  config.render.inverse_depth = scene.kind == SceneKind::kForwardFacing;
  SetRenderBackgrounds(checkpoint.config, scene.background, &config.render);  // the camera path's frames
  config.render.termination = o.termination;
  config.render_scale = o.render_scale;
  config.feature_scale = feature_scale;
  config.chunk_rays = o.chunk_rays;
  config.mirror_average = o.mirror_average;

  const fs::path staged = MakeStagingDirectory(ws.RendersDir());
  try {
    fs::create_directories(staged / "views");
    // Targets: held-out photos from the 3 nearest sources, or each source from the others.
    const bool holdout = !test.empty();
    json stills = json::array();
    for (int t : holdout ? test : train) {
      std::vector<int> candidates;
      for (int i : train)
        if (i != t) candidates.push_back(i);
      const std::vector<int> sources = NearestViews(scene, t, candidates, 3);
      config.progress = Progress("render: " + scene.views[t].name);
      const ViewResult r = RenderTarget(network, scene, t, sources, config, &cache);
      SaveImageRgb(staged / "views" / (Stem(r.name) + ".png"), r.rgb);
      SaveImageRgb(staged / "views" / (Stem(r.name) + "_depth.png"), ColouriseDepth(r.depth, r.near, r.far));
      json names = json::array();
      for (int i : sources) names.push_back(scene.views[i].name);
      const double rays = std::round(scene.width() * o.render_scale) * std::round(scene.height() * o.render_scale);
      stills.push_back({{"view", r.name}, {"target", holdout ? "holdout" : "leave-one-out"}, {"sources", names}, {"seconds", r.seconds},
                        {"rays_per_second", rays / r.seconds}, {"samples_per_ray", r.samples_per_ray}, {"near", r.near}, {"far", r.far}});
      std::printf("render: %s from %zu sources, %.1f s (%.0f rays/s, %.1f samples/ray)\n", r.name.c_str(), sources.size(), r.seconds,
                  rays / r.seconds, r.samples_per_ray);
      std::fflush(stdout);
    }
    std::string video;
    if (o.path_frames > 0) {
      fs::create_directories(staged / "path");
      const std::vector<Rigid3> path = CameraPath(scene, train, o.path_frames);
      const TrainingView& first = scene.views[train.front()];
      const double scale = static_cast<double>(o.path_size) / std::max(scene.width(), scene.height());
      const int width = std::max(2, 2 * static_cast<int>(std::lround(scene.width() * scale / 2)));  // even sizes for H.264
      const int height = std::max(2, 2 * static_cast<int>(std::lround(scene.height() * scale / 2)));
      // Rays at render_scale of the frame size, upsampled, as for the stills.
      const int rw = std::max(2, static_cast<int>(std::lround(width * o.render_scale)));
      const int rh = std::max(2, static_cast<int>(std::lround(height * o.render_scale)));
      const Camera camera = first.camera.Scaled(rw, rh);
      const SourceViews sources = cache.Sources(network, scene, train, feature_scale);
      const std::optional<SourceViews> mirrored =
          o.mirror_average ? std::optional<SourceViews>(cache.Sources(network, mirror, train, feature_scale, true)) : std::nullopt;
      double near = 1e300, far = 0;
      for (int i : train) near = std::min(near, RayRange(scene.views[i]).first), far = std::max(far, RayRange(scene.views[i]).second);
      const auto progress = Progress("render: camera path");
      std::vector<cv::Mat> frames;
      for (size_t f = 0; f < path.size(); ++f) {
        RenderedImage image = RenderImage(network, sources, ToTensors(camera, path[f]), rw, rh, near, far, config.render, o.chunk_rays);
        if (mirrored)
          AverageWithMirrored(&image, RenderImage(network, *mirrored, ToTensors(MirroredCamera(camera), MirroredPose(path[f])), rw, rh, near, far,
                                                  config.render, o.chunk_rays));
        cv::Mat frame = image.rgb;
        if (rw != width || rh != height) cv::resize(image.rgb, frame, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
        char name[32];
        std::snprintf(name, sizeof(name), "%03zu.png", f);
        SaveImageRgb(staged / "path" / name, frame);
        frames.push_back(frame);
        progress(static_cast<double>(f + 1) / path.size());
      }
      // MP4 through ffmpeg; GIF (our own encoder) when asked for or when ffmpeg is missing or fails.
      if (o.video != "gif") {
        try {
          const ProcessResult result = RunProcess({"ffmpeg", "-y", "-loglevel", "error", "-framerate", "15", "-i", (staged / "path" / "%03d.png").string(),
                                                   "-c:v", "libx264", "-pix_fmt", "yuv420p", (staged / "path.mp4").string()},
                                                  staged / "ffmpeg.log");
          if (result.exit_status == 0) video = "path.mp4";
          else std::printf("render: ffmpeg failed (see renders/ffmpeg.log); writing a GIF instead\n");
        } catch (const Error& e) {
          std::printf("render: no ffmpeg (%s); writing a GIF instead\n", e.what());
        }
        if (video.empty() && o.video == "mp4") throw Error("render: --video mp4 needs a working ffmpeg (scripts/setup.sh installs it); use --video auto or gif without it");
      }
      if (video.empty()) {
        WriteAnimatedGif(staged / "path.gif", frames, 7);  // 7 cs: the MP4's 15 frames per second
        video = "path.gif";
      }
    }
    WriteFileAtomic(staged / "stills.json", json{{"views", stills},
                                                 {"weights", weights.path},
                                                 {"finetuned", weights.finetuned},
                                                 {"finetune_steps", weights.finetune_steps},
                                                 {"resolution", {scene.width(), scene.height()}},
                                                 {"render_scale", o.render_scale},
                                                 {"feature_scale", feature_scale},
                                                 {"feature_source", feature_source},
                                                 {"coarse_samples", config.render.coarse_samples},
                                                 {"fine_samples", config.render.fine_samples},
                                                 {"termination", o.termination},
                                                 {"mirror_average", o.mirror_average},
                                                 {"video", video},
                                                 {"path_frames", o.path_frames}}
                                                    .dump(2) +
                                                "\n");
  } catch (...) {
    std::error_code ec;
    fs::remove_all(staged, ec);
    throw;
  }
  ReplaceDirectory(staged, ws.RendersDir());
  ws.WriteStage("render", DoneRecord(ws, RenderParams(o, weights.digest), {{weights.path, weights.digest}}, {ws.RendersDir()}, timer));
  std::printf("render: wrote %s\n", ws.RendersDir().string().c_str());
}

// ---- eval

void EvalStageOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (!lpips.empty() && !fs::exists(lpips)) throw Error(Msg() << lpips << ": LPIPS weights not found");
}

void EvalStage(const EvalStageOptions& o) {
  const StageTimer timer;
  const Workspace ws(o.workspace);
  CheckWorkspaceUsable(ws);
  RequireStage(ws, "render", "eval");
  const StageRecord infer = RequireStage(ws, "infer", "eval");
  const json stills = json::parse(ReadFile(StillsPath(ws)), nullptr, false);
  if (stills.is_discarded() || !stills.contains("views")) throw Error(Msg() << StillsPath(ws).string() << ": malformed; rerun `sparsenvs render`");
  const TrainingScene scene = WorkspaceScene(ws, infer.params.value("resolution", 504));
  std::optional<torch::jit::script::Module> lpips;
  if (!o.lpips.empty()) {
    try {
      lpips = torch::jit::load(o.lpips);
    } catch (const c10::Error& e) {
      throw Error(Msg() << o.lpips << ": not a TorchScript module (" << FirstLine(e.what()).substr(0, 120) << ")");
    }
    lpips->eval();
  }
  auto lpips_distance = [&](const cv::Mat& a, const cv::Mat& b) {
    torch::NoGradGuard no_grad;
    auto to_input = [](const cv::Mat& image) { return (ToFloatImage(ImageToUint8(image)) * 2 - 1).unsqueeze(0); };
    try {
      return lpips->forward({to_input(a), to_input(b)}).toTensor().mean().item<double>();
    } catch (const c10::Error& e) {
      throw Error(Msg() << o.lpips << ": forward(a, b) on two [1,3,H,W] images failed (" << FirstLine(e.what()).substr(0, 120) << ")");
    }
  };

  const fs::path staged = MakeStagingDirectory(ws.MetricsDir());
  json per_view = json::array();
  std::ostringstream csv, rows;
  csv << "view,target,sources,psnr,ssim" << (lpips ? ",lpips" : "") << ",seconds,rays_per_second,samples_per_ray\n";
  double psnr = 0, ssim = 0, lpips_sum = 0, seconds = 0, rays_per_second = 0;
  int count = 0;
  try {
    fs::create_directories(staged / "views");
    for (const json& v : stills["views"]) {
      const std::string name = v.at("view");
      const auto it = std::find_if(scene.views.begin(), scene.views.end(), [&](const TrainingView& t) { return t.name == name; });
      if (it == scene.views.end()) throw Error(Msg() << StillsPath(ws).string() << ": view " << name << " is not in the scene; rerun `sparsenvs render`");
      const fs::path render_path = ws.RendersDir() / "views" / (Stem(name) + ".png");
      const cv::Mat render = LoadImageRgb(render_path);
      const cv::Mat truth = TensorToImage(ToFloatImage(it->image));
      if (render.size() != truth.size())
        throw Error(Msg() << render_path.string() << ": is " << render.cols << "x" << render.rows << ", the scene's views " << truth.cols << "x"
                          << truth.rows << "; rerun `sparsenvs render`");
      const double p = Psnr(render, truth), s = Ssim(render, truth);
      SaveImageRgb(staged / "views" / (Stem(name) + "_truth.png"), truth);
      SaveImageRgb(staged / "views" / (Stem(name) + "_error.png"), ErrorMap(render, truth));
      std::string sources;
      for (const auto& n : v.at("sources")) sources += (sources.empty() ? "" : " ") + n.get<std::string>();
      json row = {{"view", name}, {"target", v.at("target")}, {"sources", sources}, {"psnr", p}, {"ssim", s},
                  {"seconds", v.at("seconds")}, {"rays_per_second", v.at("rays_per_second")}, {"samples_per_ray", v.at("samples_per_ray")}};
      csv << name << "," << v.at("target").get<std::string>() << "," << sources << "," << p << "," << s;
      if (lpips) {
        const double l = lpips_distance(render, truth);
        row["lpips"] = l;
        lpips_sum += l;
        csv << "," << l;
      }
      csv << "," << v.at("seconds").get<double>() << "," << v.at("rays_per_second").get<double>() << ","
          << v.at("samples_per_ray").get<double>() << "\n";
      per_view.push_back(row);
      // The depth map's colours (ColouriseDepth): turbo over inverse depth, red at near, blue at far.
      char depth_caption[128] = "depth: red near, blue far";
      if (v.contains("near") && v.contains("far"))
        std::snprintf(depth_caption, sizeof(depth_caption), "depth: red at %.3g, blue at %.3g", v["near"].get<double>(), v["far"].get<double>());
      char cells[512];
      std::snprintf(cells, sizeof(cells), "<td colspan=4>PSNR %.2f dB &middot; SSIM %.3f &middot; %.1f s</td>", p, s, v.at("seconds").get<double>());
      const std::string stem = HtmlEscape(Stem(name));
      rows << "<tr><th colspan=4>" << HtmlEscape(name) << " (" << HtmlEscape(v.at("target").get<std::string>()) << ", sources "
           << HtmlEscape(sources) << ")</th></tr>\n<tr><td><img src=\"views/" << stem << "_truth.png\"><br>ground truth</td>"
           << "<td><img src=\"../renders/views/" << stem << ".png\"><br>render</td><td><img src=\"views/" << stem
           << "_error.png\"><br>|error| &times; 4</td><td><img src=\"../renders/views/" << stem << "_depth.png\"><br>" << depth_caption << "</td></tr>\n<tr>"
           << cells << "</tr>\n";
      psnr += p, ssim += s, seconds += v.at("seconds").get<double>(), rays_per_second += v.at("rays_per_second").get<double>();
      ++count;
    }
    if (count == 0) throw Error(Msg() << StillsPath(ws).string() << ": no rendered views to evaluate");
    psnr /= count, ssim /= count, seconds /= count, rays_per_second /= count;
    const std::string target = stills["views"][0].at("target");
    json metrics = {{"targets", target}, {"views", count}, {"psnr", psnr}, {"ssim", ssim}, {"seconds_per_view", seconds},
                    {"rays_per_second", rays_per_second}, {"weights", stills.value("weights", "")}, {"finetuned", stills.value("finetuned", false)},
                    {"finetune_steps", stills.value("finetune_steps", 0)}, {"resolution", stills.value("resolution", json::array())},
                    {"render_scale", stills.value("render_scale", 1.0)}, {"mirror_average", stills.value("mirror_average", false)},
                    {"per_view", per_view}};
    if (lpips) metrics["lpips"] = lpips_sum / count;
    WriteFileAtomic(staged / "metrics.json", metrics.dump(2) + "\n");
    WriteFileAtomic(staged / "per_view.csv", csv.str());

    std::string curve;
    if (fs::exists(FinetuneDir(ws) / "training_curve.png")) {
      fs::copy_file(FinetuneDir(ws) / "training_curve.png", staged / "finetune_curve.png");
      curve = "<h2>Fine-tuning</h2><img class=wide src=\"finetune_curve.png\">";
    }
    std::string speed;
    if (fs::exists(ws.root() / "bench" / "bench.png")) speed = "<h2>Speed against error</h2><img class=wide src=\"../bench/bench.png\">";
    const std::string video = stills.value("video", "");
    std::string path;
    if (video.size() > 4 && video.substr(video.size() - 4) == ".gif") path = "<h2>Camera path</h2><img src=\"../renders/" + video + "\">";
    else if (!video.empty()) path = "<h2>Camera path</h2><video src=\"../renders/" + video + "\" controls loop autoplay muted></video>";
    char summary[512];
    std::snprintf(summary, sizeof(summary),
                  "<table class=summary><tr><th>targets</th><th>views</th><th>PSNR (dB)</th><th>SSIM</th>%s<th>s / view</th><th>rays/s</th></tr>"
                  "<tr><td>%s</td><td>%d</td><td>%.2f</td><td>%.3f</td>%s<td>%.1f</td><td>%.0f</td></tr></table>",
                  lpips ? "<th>LPIPS</th>" : "", HtmlEscape(target).c_str(), count, psnr, ssim,
                  lpips ? ("<td>" + std::to_string(lpips_sum / count) + "</td>").c_str() : "", seconds, rays_per_second);
    std::ostringstream html;
    html << "<!doctype html>\n<html><head><meta charset=utf-8><title>sparsenvs report: " << HtmlEscape(scene.name) << "</title>\n<style>"
         << "body{font-family:sans-serif;margin:2em;color:#222}table{border-collapse:collapse}td,th{padding:4px 8px;text-align:center}"
         << "table.summary td,table.summary th{border:1px solid #ccc}img{max-width:320px}img.wide{max-width:800px}</style></head><body>\n"
         << "<h1>sparsenvs report: " << HtmlEscape(scene.name) << "</h1>\n<p>Weights " << HtmlEscape(stills.value("weights", ""))
         << (stills.value("finetuned", false) ? " (fine-tuned " + std::to_string(stills.value("finetune_steps", 0)) + " steps)" : " (no fine-tuning)")
         << ", " << scene.width() << "&times;" << scene.height() << ", rays at scale " << stills.value("render_scale", 1.0)
         << (stills.value("mirror_average", false) ? ", averaged with the mirrored scene's renders" : "") << ", generated "
         << UtcNow() << ".</p>\n"
         << summary << "\n<h2>Views</h2>\n<table>\n" << rows.str() << "</table>\n" << path << curve << speed << "\n</body></html>\n";
    WriteFileAtomic(staged / "report.html", html.str());
  } catch (...) {
    std::error_code ec;
    fs::remove_all(staged, ec);
    throw;
  }
  ReplaceDirectory(staged, ws.MetricsDir());
  ws.WriteStage("eval", DoneRecord(ws, {{"lpips", o.lpips}}, {{ws.Relative(StillsPath(ws)), DigestFile(StillsPath(ws))}},
                                   {ws.MetricsDir()}, timer));
  std::printf("eval: %d %s views, PSNR %.2f dB, SSIM %.3f, %.1f s per view; report %s\n", count,
              stills["views"][0].at("target").get<std::string>().c_str(), psnr, ssim, seconds,
              (ws.MetricsDir() / "report.html").string().c_str());
}

// ---- run

void RunOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (finetune < 0) throw Error("--finetune must be >= 0");
  if (focal_px < 0) throw Error("--focal-px must be positive (or 0 for the EXIF focal)");
  InferOptions{workspace, kDefaultCheckpoint, resolution, feature_scale, feature_source}.Check();
  CheckVideoFormat(video);
  static const std::set<std::string> stages = {"sfm", "register", "normalize", "infer", "finetune", "render", "eval"};
  for (const std::string* s : {&from, &only})
    if (!s->empty() && !stages.count(*s)) throw Error(Msg() << "unknown stage '" << *s << "' (sfm, register, normalize, infer, finetune, render, eval)");
  if (!from.empty() && !only.empty()) throw Error("give --from or --only, not both");
}

void RunPipeline(const RunOptions& o) {
  const Workspace ws(o.workspace);
  CheckWorkspaceUsable(ws);
  // A stage is up to date when its record is done with the same parameters (and inputs, where
  // given) and its outputs still have the recorded digests, or were since rewritten by a later
  // stage that records them too (register adds photos and poses to sfm's folders).
  // absent: for a key a record may lack (an option newer than the record), the value that means.
  auto up_to_date = [&](const std::string& stage, const json& params, const std::map<std::string, std::string>* inputs, const json& absent) {
    const std::optional<StageRecord> r = ws.ReadStage(stage);
    if (!r || r->status != "done") return false;
    for (const auto& [key, value] : params.items())
      if (r->params.contains(key) ? r->params[key] != value : !absent.contains(key) || absent[key] != value) return false;
    if (inputs && r->inputs != *inputs) return false;
    const json manifest = ws.ReadManifest();
    const json stages = manifest.value("stages", json::object());
    for (const auto& [path, digest] : r->outputs) {
      const fs::path p = ws.root() / path;
      if (!fs::exists(p)) return false;
      if ((fs::is_directory(p) ? DigestDirectory(p) : DigestFile(p)) == digest) continue;
      bool rewritten = false;
      for (const auto& [other, record] : stages.items())
        rewritten = rewritten || (other != stage && record.value("finished_at", "") > r->finished_at &&
                                  record.value("outputs", json::object()).contains(path));
      if (!rewritten) return false;
    }
    return true;
  };
  bool rerun = o.force;  // once a stage runs, every later one runs too
  bool started = o.from.empty();
  int ran = 0;
  auto stage = [&](const std::string& name, const json& params, const std::map<std::string, std::string>* inputs, const std::function<void()>& body,
                   const json& absent = json::object()) {
    if (!o.only.empty() && name != o.only) return;
    if (name == o.from) started = true, rerun = true;
    if (!started) return;
    if (!rerun && o.only.empty() && up_to_date(name, params, inputs, absent)) {
      std::printf("run: %s is up to date\n", name.c_str());
      return;
    }
    std::printf("run: %s\n", name.c_str());
    std::fflush(stdout);
    body();
    rerun = true;
    ++ran;
  };

  if (o.images.empty() && !ws.ReadStage("sfm") && !ws.HasScene()) throw Error("missing --images (the workspace has no sfm run or scene yet)");
  if (!o.images.empty()) {
    const auto photos = PhotoDigests(ListImages(o.images));
    SfmOptions sfm;
    sfm.images = o.images;
    sfm.workspace = o.workspace;
    sfm.force = o.force;
    sfm.focal_px = o.focal_px;
    stage("sfm", {{"camera_model", sfm.camera_model}, {"focal_px", sfm.focal_px}, {"max_image_size", sfm.max_image_size}}, &photos,
          [&] {
            const SfmSummary s = RunSfm(sfm);
            std::printf("sfm: %s registered %d/%d photos, %d points, focal %.1f px (%s), %.1f s\n", s.mapper.c_str(), s.registered, s.images,
                        s.points, s.focal_px, s.focal_source.c_str(), s.seconds);
          });
    if (!o.holdout.empty()) {
      const auto held = PhotoDigests(ListImages(o.holdout));
      stage("register", json::object(), &held, [&] {
        for (const std::string& name : RegisterPhotos({o.workspace, o.holdout})) std::printf("register: %s is a test view\n", name.c_str());
      });
    }
    stage("normalize", json::object(), nullptr, [&] { Normalize({o.workspace}); });
  }
  const std::string located = LocateWeights(o.checkpoint);
  if (!fs::exists(located)) throw Error(Msg() << o.checkpoint << ": weights not found (give --checkpoint)");
  const std::map<std::string, std::string> weights = {{o.checkpoint, DigestFile(located)}};
  stage("infer",
        {{"checkpoint", o.checkpoint}, {"resolution", o.resolution}, {"feature_scale", o.feature_scale}, {"feature_source", o.feature_source}},
        &weights, [&] { Infer({o.workspace, o.checkpoint, o.resolution, o.feature_scale, o.feature_source}); });
  if (o.finetune > 0) {
    FinetuneOptions f;
    f.workspace = o.workspace;
    f.steps = o.finetune;
    stage("finetune", {{"steps", f.steps}, {"lr", f.lr}, {"batch_rays", f.batch_rays}, {"seed", f.seed}}, nullptr, [&] { Finetune(f); });
  } else if (const auto f = ws.ReadStage("finetune"); f && f->status == "done") {
    std::printf("run: the workspace holds weights fine-tuned for %d steps; render and eval use them\n", f->params.value("steps", 0));
  }
  RenderStageOptions r;
  r.workspace = o.workspace;
  r.render_scale = o.render_scale;
  r.path_frames = o.path_frames;
  r.path_size = o.path_size;
  r.video = o.video;
  r.mirror_average = o.mirror_average;
  const std::string active = ws.ReadStage("infer") ? ActiveWeights(ws, "render").digest : "";
  json render_params = RenderParams(r, active);
  for (const char* key : {"coarse_samples", "fine_samples"}) render_params.erase(key);  // not options of run
  render_params["mirror_average"] = r.mirror_average;
  stage("render", render_params, nullptr, [&] { RenderStage(r); }, {{"mirror_average", false}});
  stage("eval", {{"lpips", ""}}, nullptr, [&] { EvalStage({o.workspace, ""}); });
  if (ran == 0) std::printf("run: nothing to do; every stage of %s is up to date\n", o.workspace.c_str());
  else if (fs::exists(ws.MetricsDir() / "report.html"))
    std::printf("run: renders in %s, metrics in %s, report %s\n", ws.RendersDir().string().c_str(), (ws.MetricsDir() / "metrics.json").string().c_str(),
                (ws.MetricsDir() / "report.html").string().c_str());
}

}  // namespace sparsenvs
