#include "pipeline/train.h"

#include <ATen/Parallel.h>
#include <torch/csrc/autograd/autograd.h>

#include <algorithm>
#include <atomic>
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
#include "pipeline/checkpoint.h"
#include "pipeline/distributed.h"
#include "pipeline/plot.h"
#include "pipeline/training_data.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using nlohmann::json;
namespace {

std::atomic<bool> g_stop_requested{false};
extern "C" void RequestStop(int) { g_stop_requested = true; }

int64_t RandomInt(at::Generator& generator, int64_t n) { return torch::randint(n, {1}, generator, torch::kLong).item<int64_t>(); }

json OptionsToJson(const TrainOptions& o) {
  json j = {{"data", o.data}, {"extra_scenes", o.extra_scenes}, {"validation_scenes", o.validation_scenes}, {"batch_rays", o.batch_rays},
          {"lr", o.lr}, {"lr_end", o.lr_end}, {"lr_decay_steps", o.lr_decay_steps}, {"min_views", o.min_views},
          {"max_views", o.max_views}, {"max_image_size", o.max_image_size}, {"seed", o.seed},
          {"data_fraction", o.data_fraction}, {"mirror", o.mirror}, {"pool_factor_max", o.pool_factor_max},
          {"min_samples", o.min_samples}, {"max_samples", o.max_samples}, {"init", o.init_checkpoint},
          {"feature_scale", o.feature_scale},
          {"freeze_features", o.freeze_features}, {"init_adam", o.init_adam},
          {"composite_background", o.composite_background}};
  if (!o.learn.empty()) j["learn"] = o.learn;  // absent: every module learns (runs before the option)
  return j;
}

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

struct LogRow {
  int step;
  double loss, psnr, lr, seconds;
};

std::vector<LogRow> ReadLog(const fs::path& path) {
  std::vector<LogRow> rows;
  if (!fs::exists(path)) return rows;
  std::istringstream in(ReadFile(path));
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    LogRow r{};
    if (std::sscanf(line.c_str(), "%d,%lf,%lf,%lf,%lf", &r.step, &r.loss, &r.psnr, &r.lr, &r.seconds) == 5) rows.push_back(r);
  }
  return rows;
}

void WriteLog(const fs::path& path, const std::vector<LogRow>& rows) {
  std::ostringstream out;
  out << "step,loss,psnr,lr,seconds\n";
  for (const LogRow& r : rows) {
    char line[160];
    std::snprintf(line, sizeof(line), "%d,%.6f,%.4f,%.6g,%.1f\n", r.step, r.loss, r.psnr, r.lr, r.seconds);
    out << line;
  }
  WriteFileAtomic(path, out.str());
}

struct ValidationRow {
  int step;
  std::string scene;
  double psnr;
};

void PlotLog(const fs::path& path, const std::vector<LogRow>& rows, const std::vector<ValidationRow>& validation) {
  PlotSeries train{"train PSNR (batch)", {}, {}}, smooth{"train PSNR (avg of 20 logs)", {}, {}};
  double window = 0;
  for (size_t i = 0; i < rows.size(); ++i) {
    train.x.push_back(rows[i].step);
    train.y.push_back(rows[i].psnr);
    window += rows[i].psnr - (i >= 20 ? rows[i - 20].psnr : 0);
    smooth.x.push_back(rows[i].step);
    smooth.y.push_back(window / std::min<size_t>(i + 1, 20));
  }
  std::vector<PlotSeries> series = {train, smooth};
  for (const ValidationRow& r : validation) {
    auto it = std::find_if(series.begin(), series.end(), [&](const PlotSeries& s) { return s.label == "validation " + r.scene; });
    if (it == series.end()) it = series.insert(series.end(), PlotSeries{"validation " + r.scene, {}, {}, true});
    it->x.push_back(r.step);
    it->y.push_back(r.psnr);
  }
  PlotToPng(path, "sparsenvs training", "step", "PSNR (dB)", series);
}

// Renders fixed pixels of the validation views from their nearest sources: PSNR in dB.
double Validate(Network& network, const TrainingScene& scene, const NetworkConfig& config, double feature_scale) {
  torch::NoGradGuard no_grad;
  at::Generator generator = at::detail::createCPUGenerator(1234);
  std::vector<int> all(scene.views.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  double mse_sum = 0;
  int count = 0;
  for (int target : {0, static_cast<int>(scene.views.size()) / 2}) {
    const std::vector<int> sources = NearestViews(scene, target, all, 3);
    const SourceViews s = EncodeSources(network, scene, sources, feature_scale);
    const TrainingView& view = scene.views[target];
    const torch::Tensor pick = torch::randint(scene.width() * scene.height(), {1024}, generator, torch::kLong);
    const PixelSample sample = SamplePixels(view, pick);
    const auto [near, far] = RayRange(view);
    const RayBatch rays = PixelRays(view.tensors, sample.pixels, near, far);
    RenderOptions options;
    options.coarse_samples = config.coarse_samples;
    options.fine_samples = config.fine_samples;
    options.inverse_depth = scene.kind == SceneKind::kForwardFacing;
    options.background = RenderBackground(config, scene.background);
    const RenderOutput out = RenderRays(network, s, rays, options);
    mse_sum += torch::mse_loss(out.best().rgb, sample.colours).item<double>();
    ++count;
  }
  return -10 * std::log10(mse_sum / count);
}

// The sum over threads, in thread order, of gradient i of per-thread lists [thread][input];
// undefined where no thread has one.
torch::Tensor SumOverThreads(const std::vector<std::vector<torch::Tensor>>& grads, size_t i) {
  torch::Tensor sum;
  for (const auto& g : grads)
    if (g[i].defined()) sum = sum.defined() ? sum + g[i] : g[i];
  return sum;
}

}  // namespace

StepOutput StepOnThreads(Network& network, SourceViews s, const RayBatch& rays, const torch::Tensor& colours, const RenderOptions& render,
                         const std::vector<torch::Tensor>& per_ray, int threads) {
  TORCH_CHECK(rays.coarse_uniforms.defined(), "StepOnThreads: the rays' jitter must be drawn beforehand");
  const int64_t r = rays.origins.size(0);
  const torch::Tensor maps = s.features;
  const bool encode = maps.requires_grad();
  if (encode) s.features = maps.detach().requires_grad_(true);  // the rays' graphs end here
  std::vector<torch::Tensor> inputs = per_ray;
  if (encode) inputs.push_back(s.features);
  const int parts = static_cast<int>(std::min<int64_t>(threads, r));
  std::vector<std::vector<torch::Tensor>> grads(parts);
  std::vector<torch::Tensor> losses(parts), rgbs(parts);
  RenderOptions options = render;
  options.generator = c10::nullopt;
  at::parallel_for(0, parts, 1, [&](int64_t begin, int64_t end) {
    torch::AutoGradMode grad(true);
    for (int64_t k = begin; k < end; ++k) {
      const int64_t from = r * k / parts, to = r * (k + 1) / parts;
      auto part = [&](const torch::Tensor& x) { return x.defined() ? x.slice(0, from, to) : x; };
      const RayBatch share{part(rays.origins), part(rays.directions), part(rays.near), part(rays.far), part(rays.coarse_uniforms),
                           part(rays.fine_uniforms)};
      const RenderOutput out = RenderRays(network, s, share, options);
      const torch::Tensor loss = RenderLoss(out, part(colours)) * (static_cast<double>(to - from) / r);
      grads[k] = torch::autograd::grad({loss}, inputs, {}, false, false, /*allow_unused=*/true);
      losses[k] = loss.detach();
      rgbs[k] = out.best().rgb.detach();
    }
  });
  for (size_t i = 0; i < per_ray.size(); ++i)
    if (torch::Tensor sum = SumOverThreads(grads, i); sum.defined()) const_cast<torch::Tensor&>(per_ray[i]).mutable_grad() = sum;
  if (encode)
    if (const torch::Tensor maps_grad = SumOverThreads(grads, per_ray.size()); maps_grad.defined())
      torch::autograd::backward({maps}, {maps_grad});
  StepOutput result{losses[0], torch::cat(rgbs)};
  for (int k = 1; k < parts; ++k) result.loss = result.loss + losses[k];
  return result;
}

bool IsEvaluationScene(const std::string& folder_name) { return folder_name == "fern" || folder_name == "lego"; }

void TrainOptions::Check() const {
  if (data.empty() && extra_scenes.empty()) throw Error("no training data: give --data and/or --scene");
  if (out.empty()) throw Error("missing --out");
  if (steps < 1) throw Error("--steps must be at least 1");
  if (batch_rays < 1) throw Error("--batch-rays must be at least 1");
  if (!(lr > 0 && lr_end > 0)) throw Error("--lr and --lr-end must be positive");
  if (lr_decay_steps < 1) throw Error("--lr-decay-steps must be at least 1");
  if (min_views < 1 || max_views < min_views) throw Error("need 1 <= --min-views <= --max-views");
  if (max_image_size < 32) throw Error("--max-image-size must be at least 32");
  if (!(data_fraction >= 0 && data_fraction < 1)) throw Error("--data-fraction must be in [0, 1)");
  if (!(mirror >= 0 && mirror <= 1)) throw Error("--mirror must be in [0, 1]");
  if (!(feature_scale > 0 && feature_scale <= 4)) throw Error("--feature-scale must be in (0, 4]");
  if (init_adam && init_checkpoint.empty()) throw Error("--init-adam needs --init");
  if (frozen_maps_bytes < 0) throw Error("the budget for frozen feature maps must not be negative");
  if (step_threads < 0) throw Error("--step-threads must not be negative (0: LibTorch's thread count)");
  if (min_samples < 0 || max_samples < min_samples || (max_samples > 0 && min_samples < 2))
    throw Error("--min-samples and --max-samples: both 0 (the network's counts), or 2 <= min <= max");
  if (pool_factor_max < 2) throw Error("--pool-factor-max must be at least 2 (sources come from the 2·V nearest views or more)");
  if (log_every < 1 || checkpoint_every < 1 || validate_every < 1) throw Error("--log-every, --checkpoint-every and --validate-every must be >= 1");
  if (checkpoint_every % log_every != 0) throw Error("--checkpoint-every must be a multiple of --log-every (so a resumed log lines up)");
  if (keep_every < 0) throw Error("--keep-every must be >= 0");
  distributed.Check();
  if (batch_rays % distributed.world_size != 0)
    throw Error(Msg() << "--batch-rays " << batch_rays << " does not split evenly over " << distributed.world_size << " ranks");
  try {
    network.Check();
  } catch (const std::invalid_argument& e) {
    throw Error(e.what());
  }
}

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

TrainSummary TrainOnScenes(const TrainOptions& options, const std::vector<TrainingScene>& scenes, const std::vector<TrainingScene>& validation) {
  const fs::path out = options.out;
  const fs::path checkpoint_path = out / "latest.ckpt", log_path = out / "train_log.csv";
  if (scenes.empty()) throw Error("no training scenes");
  // With --data-fraction, the two lists the draw picks from.
  std::vector<const TrainingScene*> from_data, from_scenes;
  for (const TrainingScene& s : scenes) (s.from_data ? from_data : from_scenes).push_back(&s);
  if (options.data_fraction > 0 && (from_data.empty() || from_scenes.empty()))
    throw Error("--data-fraction needs training scenes from both --data and --scene");
  NetworkConfig config = options.network;
  int step = 0;
  std::optional<Checkpoint> resumed;
  if (options.resume && fs::exists(checkpoint_path)) {
    resumed = LoadCheckpoint(checkpoint_path);
    config = resumed->config;
    step = resumed->meta.value("step", 0);
  }
  std::optional<Checkpoint> initial;
  if (!resumed && !options.init_checkpoint.empty()) {
    initial = LoadCheckpoint(options.init_checkpoint);
    config = initial->config;
  }
  if (!resumed && options.composite_background) config.composite_background = true;
  Distributed dist(options.distributed);
  torch::manual_seed(options.seed);
  Network network(config);
  if (initial) GetWeights(*initial, network, options.init_checkpoint);
  const std::vector<torch::Tensor> encoder = network->feature_net->parameters();
  if (options.freeze_features)
    for (const torch::Tensor& p : encoder) p.set_requires_grad(false);
  if (!options.learn.empty()) LearnOnly(network, options.learn);
  // Frozen by --freeze-features or left out of --learn: each source's map is then kept (below).
  const bool features_frozen = std::none_of(encoder.begin(), encoder.end(), [](const torch::Tensor& p) { return p.requires_grad(); });
  std::vector<torch::Tensor> trained;
  for (const torch::Tensor& p : network->parameters())
    if (p.requires_grad()) trained.push_back(p);
  torch::optim::Adam adam(trained, torch::optim::AdamOptions(options.lr));
  std::vector<torch::Tensor> per_ray;  // the trained parameters outside the feature net
  {
    for (const torch::Tensor& p : trained)
      if (std::none_of(encoder.begin(), encoder.end(), [&](const torch::Tensor& e) { return e.is_same(p); })) per_ray.push_back(p);
  }
  const int threads = options.step_threads > 0 ? options.step_threads : at::get_num_threads();
  if (initial && options.init_adam) {
    if (!HasAdamState(*initial))
      std::fprintf(stderr, "notice: %s holds no optimizer state (weights only, as `grow` and `average` write them); Adam starts afresh\n",
                   options.init_checkpoint.c_str());
    GetAdamState(*initial, network, adam);
  }
  at::Generator generator = at::detail::createCPUGenerator(static_cast<uint64_t>(options.seed));
  std::vector<LogRow> log;
  std::vector<ValidationRow> validation_log;
  double seconds_before = 0;
  if (resumed) {
    GetWeights(*resumed, network, checkpoint_path.string());
    GetAdamState(*resumed, network, adam);
    generator.set_state(resumed->tensors.at("rng/generator"));
    seconds_before = resumed->meta.value("seconds", 0.0);
    for (const LogRow& r : ReadLog(log_path))
      if (r.step <= step) log.push_back(r);
    for (const auto& v : resumed->meta.value("validation", json::array())) validation_log.push_back({v[0], v[1], v[2]});
    std::cout << "train: resumed " << checkpoint_path.string() << " at step " << step << "\n";
  }
  fs::create_directories(out);

  // The weights at this step and what they came from: a kept snapshot; save adds what resuming needs.
  auto weights_now = [&](double seconds) {
    Checkpoint c;
    PutWeights(network, &c);
    c.meta = {{"step", step}, {"seconds", seconds}, {"options", OptionsToJson(options)}, {"step_threads", threads}};
    return c;
  };
  auto save = [&](double seconds) {
    Checkpoint c = weights_now(seconds);
    PutAdamState(network, adam, &c);
    c.tensors["rng/generator"] = generator.get_state();
    json validation_json = json::array();
    for (const auto& r : validation_log) validation_json.push_back({r.step, r.scene, r.psnr});
    c.meta["validation"] = validation_json;
    SaveCheckpoint(c, checkpoint_path);
    WriteLog(log_path, log);
    PlotLog(out / "training_curve.png", log, validation_log);
  };
  auto keep = [&](double seconds) { SaveCheckpoint(weights_now(seconds), out / SnapshotName(step)); };

  g_stop_requested = false;
  auto previous_int = std::signal(SIGINT, RequestStop);
  auto previous_term = std::signal(SIGTERM, RequestStop);
  const auto start = std::chrono::steady_clock::now();
  auto elapsed = [&] { return seconds_before + std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  TrainSummary summary;
  summary.first_step = step;
  double loss_sum = 0, mse_sum = 0;
  int in_window = 0;
  bool stop = false;
  // With --freeze-features: the feature maps of the views seen so far, by scene, view and mirror.
  using FrozenMapKey = std::tuple<const TrainingScene*, int, bool>;
  std::map<FrozenMapKey, torch::Tensor> frozen_maps;
  int64_t frozen_bytes = 0;
  while (step < options.steps && !stop) {
    const double lr = LearningRate(options, step);
    for (auto& group : adam.param_groups()) static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
    // The draw: scene, target view, number of sources, sources among the nearest, pixels.
    const TrainingScene& drawn = [&]() -> const TrainingScene& {
      if (options.data_fraction <= 0) return scenes[RandomInt(generator, scenes.size())];
      const bool data = torch::rand({1}, generator).item<double>() < options.data_fraction;
      const std::vector<const TrainingScene*>& list = data ? from_data : from_scenes;
      return *list[RandomInt(generator, list.size())];
    }();
    const int n = static_cast<int>(drawn.views.size());
    int target = static_cast<int>(RandomInt(generator, n));
    const int v = std::min(n - 1, options.min_views + static_cast<int>(RandomInt(generator, options.max_views - options.min_views + 1)));
    std::vector<int> sources = DrawSources(drawn, target, v, options.pool_factor_max, generator);
    const std::vector<int> drawn_sources = sources;
    // --mirror: the step sees the reflected scene, its target as view 0 and its sources after it.
    // (No draw without the option, so runs without it draw as they always did.)
    TrainingScene reflected;
    const bool mirror = options.mirror > 0 && torch::rand({1}, generator).item<double>() < options.mirror;
    if (mirror) {
      reflected.name = drawn.name;
      reflected.kind = drawn.kind;
      reflected.views.push_back(MirroredView(drawn.views[target]));
      for (int& source : sources) {
        reflected.views.push_back(MirroredView(drawn.views[source]));
        source = static_cast<int>(reflected.views.size()) - 1;
      }
      target = 0;
    }
    const TrainingScene& scene = mirror ? reflected : drawn;
    const TrainingView& view = scene.views[target];
    const torch::Tensor pick = torch::randint(scene.width() * scene.height(), {options.batch_rays}, generator, torch::kLong);
    const PixelSample sample = SamplePixels(view, pick);
    const auto [near, far] = RayRange(view);
    // The batch's jitter is drawn here for every ray, so that each rank's share of the rays samples
    // exactly as the whole batch would on one rank (the same draws, in the renderer's order).
    // --min/max-samples: the step's sample counts (no draw without them, as before the option).
    int coarse_samples = config.coarse_samples, fine_samples = config.fine_samples;
    if (options.max_samples > 0) {
      coarse_samples = options.min_samples + static_cast<int>(RandomInt(generator, options.max_samples - options.min_samples + 1));
      fine_samples = static_cast<int>(std::lround(static_cast<double>(coarse_samples) * config.fine_samples / config.coarse_samples));
    }
    ++summary.coarse_sample_counts[coarse_samples];
    const torch::Tensor coarse_uniforms = torch::rand({options.batch_rays, coarse_samples}, generator);
    const torch::Tensor fine_uniforms = fine_samples > 0 ? torch::rand({options.batch_rays, fine_samples}, generator) : torch::Tensor();
    const auto [begin, end] = dist.Share(options.batch_rays);
    auto share = [&, begin = begin, end = end](const torch::Tensor& x) { return x.defined() ? x.slice(0, begin, end) : x; };
    const torch::Tensor colours = share(sample.colours);

    SourceViews s;
    if (!features_frozen) {
      s = EncodeSources(network, scene, sources, options.feature_scale);
      summary.feature_maps_encoded += static_cast<int64_t>(sources.size());
    } else {
      // A frozen feature net gives a view the same map at every step: each source is encoded on
      // its own (so a kept map is the very tensor a new encoding would give) and kept while the
      // budget lasts.
      s = StackSources(scene, sources, {});
      std::vector<torch::Tensor> maps;
      for (size_t k = 0; k < sources.size(); ++k) {
        const FrozenMapKey key{&drawn, drawn_sources[k], mirror};
        if (const auto kept = frozen_maps.find(key); kept != frozen_maps.end()) {
          maps.push_back(kept->second);
          continue;
        }
        torch::NoGradGuard no_grad;
        torch::Tensor map = network->feature_net(ResizeForEncoder(s.images.slice(0, k, k + 1), options.feature_scale));
        ++summary.feature_maps_encoded;
        const int64_t bytes = map.numel() * static_cast<int64_t>(map.element_size());
        if (frozen_bytes + bytes <= options.frozen_maps_bytes) {
          frozen_maps.emplace(key, map);
          frozen_bytes += bytes;
        }
        maps.push_back(map);
      }
      s.features = torch::cat(maps);
    }
    RenderOptions render;
    render.coarse_samples = coarse_samples;
    render.fine_samples = fine_samples;
    render.inverse_depth = scene.kind == SceneKind::kForwardFacing;
    render.background = RenderBackground(config, scene.background);
    render.generator = generator;
    RayBatch rays = PixelRays(view.tensors, share(sample.pixels), near, far);
    rays.coarse_uniforms = share(coarse_uniforms);
    rays.fine_uniforms = share(fine_uniforms);
    adam.zero_grad();
    torch::Tensor loss, best_rgb;
    if (threads > 1) {
      const StepOutput o = StepOnThreads(network, s, rays, colours, render, per_ray, threads);
      loss = o.loss;
      best_rgb = o.rgb;
    } else {
      const RenderOutput result = RenderRays(network, s, rays, render);
      loss = RenderLoss(result, colours);
      loss.backward();
      best_rgb = result.best().rgb;
    }
    dist.AverageGradients(trained);
    adam.step();
    ++step;

    // Loss and error averaged over the ranks; a stop asked of any rank stops all at this step.
    torch::Tensor stats = torch::tensor({loss.item<double>(), torch::mse_loss(best_rgb, colours).item<double>(),
                                         g_stop_requested ? 1.0 : 0.0},
                                        torch::kFloat64);
    dist.Sum(stats);
    stop = stats[2].item<double>() > 0;
    loss_sum += stats[0].item<double>() / dist.world_size();
    mse_sum += stats[1].item<double>() / dist.world_size();
    ++in_window;
    if (step % options.log_every == 0) {
      const double psnr = -10 * std::log10(mse_sum / in_window);
      log.push_back({step, loss_sum / in_window, psnr, lr, elapsed()});
      if (dist.is_root()) std::printf("train: step %d loss %.5f psnr %.2f lr %.2e %.1f s\n", step, loss_sum / in_window, psnr, lr, elapsed());
      std::fflush(stdout);
      summary.last_psnr = psnr;
      loss_sum = mse_sum = 0;
      in_window = 0;
    }
    if (step % options.validate_every == 0 && dist.is_root())
      for (const TrainingScene& held_back : validation) {
        validation_log.push_back({step, held_back.name, Validate(network, held_back, config, options.feature_scale)});
        std::printf("train: step %d validation (%s) psnr %.2f\n", step, held_back.name.c_str(), validation_log.back().psnr);
      }
    if (step % options.checkpoint_every == 0 && dist.is_root()) save(elapsed());
    if (options.keep_every > 0 && step % options.keep_every == 0 && dist.is_root()) keep(elapsed());
  }
  // A resumed run with no step left to take leaves its checkpoint, log and curve as they were.
  if (dist.is_root() && (step > summary.first_step || !fs::exists(checkpoint_path))) save(elapsed());
  std::signal(SIGINT, previous_int);
  std::signal(SIGTERM, previous_term);
  summary.last_step = step;
  summary.seconds = elapsed();
  if (stop) std::cout << "train: stopped by signal at step " << step << "; checkpoint saved, rerun with --resume\n";
  return summary;
}

}  // namespace sparsenvs
