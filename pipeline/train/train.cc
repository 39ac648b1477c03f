#include "pipeline/train/train.h"

#include <ATen/Parallel.h>
#include <torch/csrc/autograd/autograd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>
#include <tuple>

#include "io/atomic_file.h"
#include "io/check.h"
#include "model/renderer.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/render/render_image.h"
#include "pipeline/render/training_data.h"
#include "pipeline/train/distributed.h"
#include "pipeline/train/few_view_losses.h"
#include "pipeline/train/train_log.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;
namespace {

std::atomic<bool> g_stop_requested{false};
extern "C" void RequestStop(int) { g_stop_requested = true; }

int64_t RandomInt(at::Generator& generator, int64_t n) { return torch::randint(n, {1}, generator, torch::kLong).item<int64_t>(); }

}  // namespace

void LearnOnly(Network& network, const std::string& learn) {
  std::vector<std::string> modules;
  for (size_t begin = 0; begin <= learn.size();) {
    const size_t end = std::min(learn.find(',', begin), learn.size());
    modules.push_back(learn.substr(begin, end - begin));
    begin = end + 1;
  }
  auto in = [](const std::string& name, const std::string& module) { return name.rfind(module + ".", 0) == 0 || name == module; };
  const auto named = network->named_parameters();
  for (const std::string& m : modules)
    if (std::none_of(named.begin(), named.end(), [&](const auto& item) { return in(item.key(), m); })) {
      std::string names, last;  // the first part of each parameter's name: the modules and the class token
      for (const auto& item : named)
        if (const std::string top = item.key().substr(0, item.key().find('.')); top != last) names += (names.empty() ? "" : ", ") + (last = top);
      throw Error(Msg() << "--learn: the network has no module '" << m << "' (its modules: " << names << ")");
    }
  for (const auto& item : named)
    if (std::none_of(modules.begin(), modules.end(), [&](const std::string& m) { return in(item.key(), m); }))
      item.value().set_requires_grad(false);
}

std::string SnapshotName(int step) {
  char name[32];
  std::snprintf(name, sizeof name, "step_%06d.ckpt", step);
  return name;
}

namespace {

double LearningRate(const TrainOptions& o, int step) {
  const double t = std::min(1.0, static_cast<double>(step) / o.lr_decay_steps);
  return o.lr * std::pow(o.lr_end / o.lr, t);
}

// With o.surface_samples > 0, *rays get their own surface intervals (the weight left out and the
// opacity of an empty ray as render's SurfaceGuide has them) and *render samples inside them; with
// `joint`, *render is set to find them from its own fine pass and render the surface pass beside it.
void UseSurfacePass(const TrainOptions& o, bool joint, Network& network, const SourceViews& sources, RayBatch* rays, RenderOptions* render) {
  if (o.surface_samples <= 0) return;
  const SurfaceGuide guide;
  if (joint) {
    render->joint_mass = guide.mass;
    render->joint_margin = o.surface_margin;
    render->joint_empty_opacity = guide.empty_opacity;
  } else {
    SetOwnSurfaceIntervals(network, sources, rays, *render, guide.mass, o.surface_margin, guide.empty_opacity);
  }
  render->surface_samples = o.surface_samples;
  render->surface_context = o.surface_context;
}

// Renders fixed pixels of the validation views from their nearest sources (with o's surface pass
// where it trains one): PSNR in dB.
double Validate(Network& network, const TrainingScene& scene, const NetworkConfig& config, const TrainOptions& o) {
  torch::NoGradGuard no_grad;
  at::Generator generator = at::detail::createCPUGenerator(1234);
  std::vector<int> all(scene.views.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  double mse_sum = 0;
  int count = 0;
  for (int target : {0, static_cast<int>(scene.views.size()) / 2}) {
    const std::vector<int> sources = NearestViews(scene, target, all, 3);
    const SourceViews s = EncodeSources(network, scene, sources, o.feature_scale);
    const TrainingView& view = scene.views[target];
    const torch::Tensor pick = torch::randint(scene.width() * scene.height(), {1024}, generator, torch::kLong);
    const PixelSample sample = SamplePixels(view, pick);
    const auto [near, far] = RayRange(view);
    RayBatch rays = PixelRays(view.tensors, sample.pixels, near, far);
    RenderOptions options;
    options.coarse_samples = config.coarse_samples;
    options.fine_samples = config.fine_samples;
    options.inverse_depth = scene.kind == SceneKind::kForwardFacing;
    options.background = RenderBackground(config, scene.background);
    UseSurfacePass(o, false, network, s, &rays, &options);
    const RenderOutput out = RenderRays(network, s, rays, options);
    mse_sum += torch::mse_loss(out.best().rgb, sample.colours).item<double>();
    ++count;
  }
  return -10 * std::log10(mse_sum / count);
}

}  // namespace

TrainSummary Train(const TrainOptions& options) {
  const fs::path out = options.out;
  const fs::path checkpoint_path = out / "latest.ckpt";
  if (fs::exists(checkpoint_path) && !options.resume)
    throw Error(Msg() << checkpoint_path.string() << ": a run already exists here; pass --resume to continue it or choose another --out");

  // Scenes: every folder under --data plus --scene folders; the validation scenes are held back.
  std::vector<fs::path> folders, data_folders;
  if (!options.data.empty()) {
    if (!fs::is_directory(options.data)) throw Error(Msg() << options.data << ": training data folder not found");
    for (const auto& entry : fs::directory_iterator(options.data))
      if (entry.is_directory()) data_folders.push_back(entry.path());
  }
  folders = data_folders;
  for (const std::string& s : options.extra_scenes) folders.emplace_back(s);
  std::sort(folders.begin(), folders.end());
  std::vector<TrainingScene> scenes;
  std::vector<TrainingScene> validation;
  for (const fs::path& folder : folders) {
    const std::string name = folder.filename().string();
    if (IsEvaluationScene(name)) throw Error(Msg() << folder.string() << ": fern and lego are evaluation scenes and are never trained on");
    const bool held_back =
        std::find(options.validation_scenes.begin(), options.validation_scenes.end(), name) != options.validation_scenes.end();
    TrainingScene scene = LoadTrainingScene(folder, options.max_image_size, options.lazy_images && !held_back);
    scene.from_data = std::find(data_folders.begin(), data_folders.end(), folder) != data_folders.end();
    std::cout << "train: scene " << name << ": " << scene.views.size() << " views " << scene.width() << "x" << scene.height() << " ("
              << ToString(scene.kind) << ")" << (held_back ? ", held back for validation" : "") << "\n";
    if (held_back) validation.push_back(std::move(scene));
    else if (scene.views.size() >= 3) scenes.push_back(std::move(scene));
  }
  if (scenes.empty()) throw Error("no training scenes with at least 3 views");
  return TrainOnScenes(options, scenes, validation);
}

namespace {

// What one step draws, in the order it draws it from the run's generator (a resumed run draws the
// same): a scene, a target view, its sources, the mirror, the pixels, the sample counts and jitter.
struct StepDraw {
  const TrainingScene* drawn = nullptr;  // the scene as loaded
  TrainingScene reflected;               // with --mirror: the target as view 0, its sources after it
  bool mirror = false;
  int target = 0;
  std::vector<int> sources, drawn_sources;  // indices into scene(), and into *drawn
  PixelSample sample;
  double near = 0, far = 0;
  int coarse_samples = 0, fine_samples = 0;
  torch::Tensor coarse_uniforms, fine_uniforms;
  torch::Tensor surface_uniforms;  // with surface_samples
  // With depth_rays: the last rays of the batch pass through sfm points; per ray of the batch the
  // point's depth and confidence (0 on the others).
  int64_t point_rays = 0;
  torch::Tensor point_depths, point_weights;
  // With unseen_rays: a pose between two views, its sources, patch pixels and jitter.
  Rigid3 unseen_pose;
  std::vector<int> unseen_sources;
  torch::Tensor unseen_pixels, unseen_coarse_uniforms, unseen_fine_uniforms;
  double unseen_near = 0, unseen_far = 0;
  const TrainingScene& scene() const { return mirror ? reflected : *drawn; }
  int64_t rays() const { return sample.pixels.size(0); }
};

// The scenes, once they are known to be something to train on (before any checkpoint is read or
// another rank is waited for).
const std::vector<TrainingScene>& CheckedScenes(const std::vector<TrainingScene>& scenes, const TrainOptions& options) {
  if (scenes.empty()) throw Error("no training scenes");
  const bool data = std::any_of(scenes.begin(), scenes.end(), [](const TrainingScene& s) { return s.from_data; });
  const bool other = std::any_of(scenes.begin(), scenes.end(), [](const TrainingScene& s) { return !s.from_data; });
  if (options.data_fraction > 0 && !(data && other)) throw Error("--data-fraction needs training scenes from both --data and --scene");
  return scenes;
}

// One training run: the network, its optimizer and generator, the logs, and the run folder.
class TrainingRun {
 public:
  TrainingRun(const TrainOptions& options, const std::vector<TrainingScene>& scenes);
  TrainSummary Loop(const std::vector<TrainingScene>& validation);

 private:
  void Resume();
  StepDraw Draw();
  SourceViews Sources(const StepDraw& d);
  SourceViews SourcesOf(const TrainingScene& scene, const TrainingScene* drawn, const std::vector<int>& views,
                        const std::vector<int>& drawn_views, bool mirror);
  void DrawUnseen(StepDraw* d);
  // The unseen-view pass of a step (TrainOptions::unseen_rays): adds its gradients; returns its loss.
  double UnseenStep(const StepDraw& d, const RenderOptions& render);
  // Forward, backward and the optimizer's step; returns this rank's loss and colour error.
  std::pair<double, double> Step(const StepDraw& d, double lr);
  Checkpoint WeightsNow(double seconds);
  void Save(double seconds);
  double Elapsed() const;

  const TrainOptions& options_;
  const std::vector<TrainingScene>& scenes_;
  std::vector<const TrainingScene*> from_data_, from_scenes_;  // with --data-fraction, the two lists a draw picks from
  const fs::path out_, checkpoint_path_, log_path_;
  NetworkConfig config_;
  int step_ = 0;
  std::optional<Checkpoint> resumed_, initial_;
  json earlier_legs_ = json::array();  // the runs the --init weights came from (PriorLegs)
  Distributed dist_;
  Network network_{nullptr};
  std::vector<torch::Tensor> encoder_, trained_, per_ray_;  // per_ray: the trained parameters outside the feature net
  bool features_frozen_ = false;  // by --freeze-features or left out of --learn: each source's map is then kept
  std::optional<torch::optim::Adam> adam_;
  int threads_ = 1;
  at::Generator generator_;
  std::vector<LogRow> log_;
  std::vector<ValidationRow> validation_log_;
  double seconds_before_ = 0;
  std::chrono::steady_clock::time_point start_;
  TrainSummary summary_;
  // With a frozen feature net: the feature maps of the views seen so far, by scene, view and mirror.
  using FrozenMapKey = std::tuple<const TrainingScene*, int, bool>;
  std::map<FrozenMapKey, torch::Tensor> frozen_maps_;
  int64_t frozen_bytes_ = 0;
  // With anchor_weight: the weights unseen views are held to, and the feature maps they gave.
  Network anchor_{nullptr};
  std::map<std::pair<const TrainingScene*, int>, torch::Tensor> anchor_maps_;
};

// The run starts fresh, from --init weights, or where its checkpoint stopped; the seed is set
// before the network is built, so that a fresh network's weights follow from it.
TrainingRun::TrainingRun(const TrainOptions& options, const std::vector<TrainingScene>& scenes)
    : options_(options),
      scenes_(CheckedScenes(scenes, options)),
      out_(options.out),
      checkpoint_path_(out_ / "latest.ckpt"),
      log_path_(out_ / "train_log.csv"),
      config_(options.network),
      resumed_(options.resume && fs::exists(checkpoint_path_) ? std::optional<Checkpoint>(LoadCheckpoint(checkpoint_path_)) : std::nullopt),
      initial_(!resumed_ && !options.init_checkpoint.empty() ? std::optional<Checkpoint>(LoadCheckpoint(options.init_checkpoint))
                                                             : std::nullopt),
      dist_(options.distributed),
      generator_(at::detail::createCPUGenerator(static_cast<uint64_t>(options.seed))) {
  for (const TrainingScene& s : scenes) (s.from_data ? from_data_ : from_scenes_).push_back(&s);
  if (resumed_) config_ = resumed_->config, step_ = MetaValue(*resumed_, "step", 0);
  if (initial_) config_ = initial_->config;
  if (!resumed_ && options.composite_background) config_.composite_background = true;
  torch::manual_seed(options.seed);
  network_ = Network(config_);
  if (initial_) GetWeights(*initial_, network_, options.init_checkpoint);
  if (initial_) earlier_legs_ = PriorLegs(*initial_, options.init_checkpoint);
  if (resumed_) earlier_legs_ = MetaValue(*resumed_, "legs", json::array());
  encoder_ = network_->feature_net->parameters();
  if (options.freeze_features)
    for (const torch::Tensor& p : encoder_) p.set_requires_grad(false);
  if (!options.learn.empty()) LearnOnly(network_, options.learn);
  features_frozen_ = std::none_of(encoder_.begin(), encoder_.end(), [](const torch::Tensor& p) { return p.requires_grad(); });
  for (const torch::Tensor& p : network_->parameters())
    if (p.requires_grad()) trained_.push_back(p);
  adam_.emplace(trained_, torch::optim::AdamOptions(options.lr));
  for (const torch::Tensor& p : trained_)
    if (std::none_of(encoder_.begin(), encoder_.end(), [&](const torch::Tensor& e) { return e.is_same(p); })) per_ray_.push_back(p);
  threads_ = options.step_threads > 0 ? options.step_threads : at::get_num_threads();
  if (initial_ && options.init_adam) {
    if (!HasAdamState(*initial_))
      std::fprintf(stderr, "notice: %s holds no optimizer state (weights only, as `grow` and `average` write them); Adam starts afresh\n",
                   options.init_checkpoint.c_str());
    GetAdamState(*initial_, network_, *adam_);
  }
  if (options.unseen_rays > 0 && options.anchor_weight > 0) {
    anchor_ = NetworkFromCheckpoint(LoadCheckpoint(options.anchor_checkpoint), options.anchor_checkpoint);
    anchor_->eval();
    for (const torch::Tensor& p : anchor_->parameters()) p.set_requires_grad(false);
  }
  if (resumed_) Resume();
  fs::create_directories(out_);
}

void TrainingRun::Resume() {
  GetWeights(*resumed_, network_, checkpoint_path_.string());
  GetAdamState(*resumed_, network_, *adam_);
  generator_.set_state(resumed_->tensors.at("rng/generator"));
  seconds_before_ = MetaValue(*resumed_, "seconds", 0.0);
  for (const LogRow& r : ReadLog(log_path_))
    if (r.step <= step_) log_.push_back(r);
  for (const json& v : MetaValue(*resumed_, "validation", json::array())) {
    ValidationRow row{};
    if (!v.is_array() || v.size() != 3 || !GetChecked(v[0], &row.step) || !v[1].is_string() || !GetChecked(v[2], &row.psnr))
      throw Error(Msg() << checkpoint_path_.string() << ": checkpoint meta 'validation' holds " << v.dump().substr(0, 40) << ", not [step, scene, psnr]");
    row.scene = v[1].get<std::string>();
    validation_log_.push_back(row);
  }
  std::cout << "train: resumed " << checkpoint_path_.string() << " at step " << step_ << "\n";
}

StepDraw TrainingRun::Draw() {
  StepDraw d;
  if (options_.data_fraction <= 0) {
    d.drawn = &scenes_[RandomInt(generator_, scenes_.size())];
  } else {
    const bool data = torch::rand({1}, generator_).item<double>() < options_.data_fraction;
    const std::vector<const TrainingScene*>& list = data ? from_data_ : from_scenes_;
    d.drawn = list[RandomInt(generator_, list.size())];
  }
  const int n = static_cast<int>(d.drawn->views.size());
  d.target = static_cast<int>(RandomInt(generator_, n));
  const int v = std::min(n - 1, options_.min_views + static_cast<int>(RandomInt(generator_, options_.max_views - options_.min_views + 1)));
  const bool spread = options_.spread > 0 && torch::rand({1}, generator_).item<double>() < options_.spread;
  d.sources = spread ? SpreadSources(*d.drawn, d.target, std::min(v, 3), generator_)
                     : DrawSources(*d.drawn, d.target, v, options_.pool_factor_max, generator_);
  d.drawn_sources = d.sources;
  // --mirror: the step sees the reflected scene. (No draw without the option, so runs without it
  // draw as they always did.)
  d.mirror = options_.mirror > 0 && torch::rand({1}, generator_).item<double>() < options_.mirror;
  if (d.mirror) {
    d.reflected.name = d.drawn->name;
    d.reflected.kind = d.drawn->kind;
    d.reflected.views.push_back(MirroredView(d.drawn->views[d.target]));
    for (int& source : d.sources) {
      d.reflected.views.push_back(MirroredView(d.drawn->views[source]));
      source = static_cast<int>(d.reflected.views.size()) - 1;
    }
    d.target = 0;
  }
  const TrainingScene& scene = d.scene();
  const TrainingView& view = scene.views[d.target];
  const ViewSupervision& extra = view.supervision;
  torch::Tensor pick = extra.trainable.defined()
                           ? extra.trainable.index_select(0, torch::randint(extra.trainable.size(0), {options_.batch_rays}, generator_, torch::kLong))
                           : torch::randint(scene.width() * scene.height(), {options_.batch_rays}, generator_, torch::kLong);
  if (options_.depth_rays > 0 && extra.point_pixels.defined() && extra.point_pixels.size(0) > 0) {
    const torch::Tensor points = torch::randint(extra.point_pixels.size(0), {options_.depth_rays}, generator_, torch::kLong);
    pick = torch::cat({pick, extra.point_pixels.index_select(0, points)});
    d.point_rays = options_.depth_rays;
    d.point_depths = torch::cat({torch::zeros({options_.batch_rays}), extra.point_depths.index_select(0, points)});
    d.point_weights = torch::cat({torch::zeros({options_.batch_rays}), extra.point_weights.index_select(0, points)});
  }
  d.sample = SamplePixels(view, pick);
  std::tie(d.near, d.far) = RayRange(view);
  // The batch's jitter is drawn here for every ray, so that each rank's share of the rays samples
  // exactly as the whole batch would on one rank (the same draws, in the renderer's order).
  // --min/max-samples: the step's sample counts (nothing is drawn without them, so the generator's sequence is that of a run without them).
  d.coarse_samples = config_.coarse_samples, d.fine_samples = config_.fine_samples;
  if (options_.max_samples > 0) {
    d.coarse_samples = options_.min_samples + static_cast<int>(RandomInt(generator_, options_.max_samples - options_.min_samples + 1));
    d.fine_samples = static_cast<int>(std::lround(static_cast<double>(d.coarse_samples) * config_.fine_samples / config_.coarse_samples));
  }
  d.coarse_uniforms = torch::rand({d.rays(), d.coarse_samples}, generator_);
  d.fine_uniforms = d.fine_samples > 0 ? torch::rand({d.rays(), d.fine_samples}, generator_) : torch::Tensor();
  if (options_.surface_samples > 0)
    d.surface_uniforms = torch::rand({d.rays(), options_.surface_samples + options_.surface_context}, generator_);
  if (options_.unseen_rays > 0) DrawUnseen(&d);
  return d;
}

// A pose on the way between two views of the scene, a fifth of the way past either end at most.
void TrainingRun::DrawUnseen(StepDraw* d) {
  const TrainingScene& scene = *d->drawn;
  const int n = static_cast<int>(scene.views.size());
  const int a = static_cast<int>(RandomInt(generator_, n));
  const int b = (a + 1 + static_cast<int>(RandomInt(generator_, n - 1))) % n;
  const double t = -0.2 + 1.4 * torch::rand({1}, generator_).item<double>();
  const TrainingView& va = scene.views[a];
  d->unseen_pose = PoseBetween(va.cam_from_world, scene.views[b].cam_from_world, t);
  d->unseen_sources = ViewsNearestPose(scene, d->unseen_pose, std::min(3, n));
  const int side = kUnseenPatch;
  d->unseen_pixels = PatchPixels(scene.width(), scene.height(), options_.unseen_rays / (side * side), side, generator_);
  const auto [near_a, far_a] = RayRange(va);
  const auto [near_b, far_b] = RayRange(scene.views[b]);
  d->unseen_near = std::min(near_a, near_b), d->unseen_far = std::max(far_a, far_b);
  d->unseen_coarse_uniforms = torch::rand({options_.unseen_rays, d->coarse_samples}, generator_);
  d->unseen_fine_uniforms = d->fine_samples > 0 ? torch::rand({options_.unseen_rays, d->fine_samples}, generator_) : torch::Tensor();
}

SourceViews TrainingRun::Sources(const StepDraw& d) { return SourcesOf(d.scene(), d.drawn, d.sources, d.drawn_sources, d.mirror); }

// views: indices into `scene` (*drawn, or its reflection with `mirror`); drawn_views: the same
// views' indices in *drawn, which name their kept maps.
SourceViews TrainingRun::SourcesOf(const TrainingScene& scene, const TrainingScene* drawn, const std::vector<int>& views,
                                   const std::vector<int>& drawn_views, bool mirror) {
  if (!features_frozen_) {
    summary_.feature_maps_encoded += static_cast<int64_t>(views.size());
    return EncodeSources(network_, scene, views, options_.feature_scale);
  }
  // A frozen feature net gives a view the same map at every step: each source is encoded on its
  // own (so a kept map is the very tensor a new encoding would give) and kept while the budget lasts.
  SourceViews s = StackSources(scene, views, {});
  std::vector<torch::Tensor> maps;
  for (size_t k = 0; k < views.size(); ++k) {
    const FrozenMapKey key{drawn, drawn_views[k], mirror};
    if (const auto kept = frozen_maps_.find(key); kept != frozen_maps_.end()) {
      maps.push_back(kept->second);
      continue;
    }
    torch::NoGradGuard no_grad;
    torch::Tensor map = network_->feature_net(ResizeForEncoder(s.images.slice(0, k, k + 1), options_.feature_scale));
    ++summary_.feature_maps_encoded;
    const int64_t bytes = map.numel() * static_cast<int64_t>(map.element_size());
    if (frozen_bytes_ + bytes <= options_.frozen_maps_bytes) {
      frozen_maps_.emplace(key, map);
      frozen_bytes_ += bytes;
    }
    maps.push_back(map);
  }
  s.features = torch::cat(maps);
  return s;
}

std::pair<double, double> TrainingRun::Step(const StepDraw& d, double lr) {
  for (auto& group : adam_->param_groups()) static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
  const auto [begin, end] = dist_.Share(d.rays());
  auto share = [&, begin = begin, end = end](const torch::Tensor& x) { return x.defined() ? x.slice(0, begin, end) : x; };
  const torch::Tensor colours = share(d.sample.colours);
  const SourceViews s = Sources(d);
  RenderOptions render;
  render.coarse_samples = d.coarse_samples;
  render.fine_samples = d.fine_samples;
  render.inverse_depth = d.scene().kind == SceneKind::kForwardFacing;
  render.background = RenderBackground(config_, d.scene().background);
  render.generator = generator_;
  RayBatch rays = PixelRays(d.scene().views[d.target].tensors, share(d.sample.pixels), d.near, d.far);
  rays.coarse_uniforms = share(d.coarse_uniforms);
  rays.fine_uniforms = share(d.fine_uniforms);
  rays.surface_uniforms = share(d.surface_uniforms);
  UseSurfacePass(options_, options_.surface_joint, network_, s, &rays, &render);
  // eq. (10), plus with point rays depth_weight times their mean weighted depth and weight-mass
  // errors (coarse + fine).
  const torch::Tensor point_depths = share(d.point_depths), point_weights = share(d.point_weights);
  const double per_point = d.point_rays > 0 ? options_.depth_weight * static_cast<double>(d.rays()) / d.point_rays : 0;
  const RayLoss ray_loss = [&](const RenderOutput& out, int64_t from, int64_t to) {
    torch::Tensor loss = RenderLoss(out, colours.slice(0, from, to));
    if (per_point > 0) {
      const torch::Tensor target = point_depths.slice(0, from, to), weight = point_weights.slice(0, from, to);
      torch::Tensor error;
      for (const CompositeOutput* c : {&out.coarse, &out.fine}) {
        if (!c->depth.defined()) continue;
        const torch::Tensor e = PointDepthError(c->depth, target, weight, d.near, d.far, render.inverse_depth) +
                                PointMassError(c->weights, c->z, target, weight, d.near, d.far, render.inverse_depth);
        error = error.defined() ? error + e : e;
      }
      loss = loss + per_point * error.mean();
    }
    return loss;
  };
  adam_->zero_grad();
  torch::Tensor loss, best_rgb;
  if (threads_ > 1) {
    const StepOutput o = StepOnThreads(network_, s, rays, ray_loss, render, per_ray_, threads_);
    loss = o.loss;
    best_rgb = o.rgb;
  } else {
    const RenderOutput result = RenderRays(network_, s, rays, render);
    loss = ray_loss(result, 0, colours.size(0));
    loss.backward();
    best_rgb = result.best().rgb;
  }
  double total = loss.item<double>();
  if (options_.unseen_rays > 0) total += UnseenStep(d, render);
  dist_.AverageGradients(trained_);
  adam_->step();
  return {total, torch::mse_loss(best_rgb, colours).item<double>()};
}

// Rays from d.unseen_pose, rendered from its nearest views: their colours held to the anchor
// weights' and their depth smooth within each patch. One graph (a few patches; no photo to split).
double TrainingRun::UnseenStep(const StepDraw& d, const RenderOptions& step_render) {
  const TrainingScene& scene = *d.drawn;
  const TrainingView& like = scene.views[d.unseen_sources.front()];  // the intrinsics of the nearest view
  RayBatch rays = PixelRays(ToTensors(like.camera, d.unseen_pose), d.unseen_pixels, d.unseen_near, d.unseen_far);
  rays.coarse_uniforms = d.unseen_coarse_uniforms;
  rays.fine_uniforms = d.unseen_fine_uniforms;
  RenderOptions render = step_render;
  render.generator = c10::nullopt;  // the jitter is the uniforms'
  RenderOutput anchored;
  if (anchor_) {
    torch::NoGradGuard no_grad;
    SourceViews a = StackSources(scene, d.unseen_sources, {});
    std::vector<torch::Tensor> maps;
    for (size_t k = 0; k < d.unseen_sources.size(); ++k) {
      torch::Tensor& map = anchor_maps_[{&scene, d.unseen_sources[k]}];  // fixed weights: one encoding per view
      if (!map.defined()) map = anchor_->feature_net(ResizeForEncoder(a.images.slice(0, k, k + 1), options_.feature_scale));
      maps.push_back(map);
    }
    a.features = torch::cat(maps);
    anchored = RenderRays(anchor_, a, rays, render);
  }
  const SourceViews s = SourcesOf(scene, &scene, d.unseen_sources, d.unseen_sources, false);
  const RenderOutput out = RenderRays(network_, s, rays, render);
  torch::Tensor loss = torch::zeros({});
  if (anchor_) {
    loss = loss + options_.anchor_weight * torch::mse_loss(out.coarse.rgb, anchored.coarse.rgb);
    if (out.fine.rgb.defined()) loss = loss + options_.anchor_weight * torch::mse_loss(out.fine.rgb, anchored.fine.rgb);
  }
  if (options_.smooth_weight > 0)
    loss = loss + options_.smooth_weight *
                      PatchRoughness(DepthCoordinate(out.best().depth, d.unseen_near, d.unseen_far, render.inverse_depth), kUnseenPatch).mean();
  if (!loss.requires_grad()) return 0;  // neither term set
  loss.backward();
  return loss.item<double>();
}

// The weights at this step and what they came from: a kept snapshot; Save adds what resuming needs.
Checkpoint TrainingRun::WeightsNow(double seconds) {
  Checkpoint c;
  PutWeights(network_, &c);
  c.meta = {{"step", step_}, {"seconds", seconds}, {"options", TrainOptionsJson(options_)}, {"step_threads", threads_}};
  if (!earlier_legs_.empty()) c.meta["legs"] = earlier_legs_;
  return c;
}

void TrainingRun::Save(double seconds) {
  Checkpoint c = WeightsNow(seconds);
  PutAdamState(network_, *adam_, &c);
  c.tensors["rng/generator"] = generator_.get_state();
  json validation_json = json::array();
  for (const auto& r : validation_log_) validation_json.push_back({r.step, r.scene, r.psnr});
  c.meta["validation"] = validation_json;
  SaveCheckpoint(c, checkpoint_path_);
  WriteLog(log_path_, log_);
  PlotLog(out_ / "training_curve.png", log_, validation_log_);
}

double TrainingRun::Elapsed() const {
  return seconds_before_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

TrainSummary TrainingRun::Loop(const std::vector<TrainingScene>& validation) {
  g_stop_requested = false;
  auto previous_int = std::signal(SIGINT, RequestStop);
  auto previous_term = std::signal(SIGTERM, RequestStop);
  start_ = std::chrono::steady_clock::now();
  summary_.first_step = step_;
  double loss_sum = 0, mse_sum = 0;
  int in_window = 0;
  bool stop = false;
  while (step_ < options_.steps && !stop) {
    const double lr = LearningRate(options_, step_);
    const StepDraw d = Draw();
    ++summary_.coarse_sample_counts[d.coarse_samples];
    const auto [loss, mse] = Step(d, lr);
    ++step_;
    // Loss and error averaged over the ranks; a stop asked of any rank stops all at this step.
    torch::Tensor stats = torch::tensor({loss, mse, g_stop_requested ? 1.0 : 0.0}, torch::kFloat64);
    dist_.Sum(stats);
    stop = stats[2].item<double>() > 0;
    loss_sum += stats[0].item<double>() / dist_.world_size();
    mse_sum += stats[1].item<double>() / dist_.world_size();
    ++in_window;
    if (step_ % options_.log_every == 0) {
      const double psnr = -10 * std::log10(mse_sum / in_window);
      log_.push_back({step_, loss_sum / in_window, psnr, lr, Elapsed()});
      if (dist_.is_root()) std::printf("train: step %d loss %.5f psnr %.2f lr %.2e %.1f s\n", step_, loss_sum / in_window, psnr, lr, Elapsed());
      std::fflush(stdout);
      summary_.last_psnr = psnr;
      loss_sum = mse_sum = 0;
      in_window = 0;
    }
    if (step_ % options_.validate_every == 0 && dist_.is_root())
      for (const TrainingScene& held_back : validation) {
        validation_log_.push_back({step_, held_back.name, Validate(network_, held_back, config_, options_)});
        std::printf("train: step %d validation (%s) psnr %.2f\n", step_, held_back.name.c_str(), validation_log_.back().psnr);
      }
    if (step_ % options_.checkpoint_every == 0 && dist_.is_root()) Save(Elapsed());
    if (options_.keep_every > 0 && step_ % options_.keep_every == 0 && dist_.is_root())
      SaveCheckpoint(WeightsNow(Elapsed()), out_ / SnapshotName(step_));
  }
  // A resumed run with no step left to take leaves its checkpoint, log and curve as they were.
  if (dist_.is_root() && (step_ > summary_.first_step || !fs::exists(checkpoint_path_))) Save(Elapsed());
  std::signal(SIGINT, previous_int);
  std::signal(SIGTERM, previous_term);
  summary_.last_step = step_;
  summary_.seconds = Elapsed();
  if (stop) std::cout << "train: stopped by signal at step " << step_ << "; checkpoint saved, rerun with --resume\n";
  return summary_;
}

}  // namespace

TrainSummary TrainOnScenes(const TrainOptions& options, const std::vector<TrainingScene>& scenes, const std::vector<TrainingScene>& validation) {
  TrainingRun run(options, scenes);
  return run.Loop(validation);
}

}  // namespace sparsenvs
