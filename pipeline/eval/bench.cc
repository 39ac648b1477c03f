#include "pipeline/eval/bench.h"

#include <ATen/Parallel.h>

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <thread>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "model/blas.h"
#include "pipeline/common/plot.h"
#include "pipeline/eval/protocol.h"
#include "pipeline/render/checkpoint.h"

namespace sparsenvs {
namespace fs = std::filesystem;
namespace {

// One setting of a configuration: its range, what it changes, and how.
struct Key {
  const char* name;
  const char* meaning;                            // for --help: range and what it changes
  bool (*apply)(double value, ViewConfig*);       // false: value out of range
};

bool IsSwitch(double v) { return v == 0 || v == 1; }

// The settings a --sweep or --config may change; --help and the parser read this one list.
const Key kKeys[] = {
    {"coarse", ">= 2: coarse samples per ray", [](double v, ViewConfig* c) { return v >= 2 && (c->render.coarse_samples = static_cast<int>(v), true); }},
    {"fine", ">= 0: fine samples per ray", [](double v, ViewConfig* c) { return v >= 0 && (c->render.fine_samples = static_cast<int>(v), true); }},
    {"views", ">= 1: source views", [](double v, ViewConfig* c) { return v >= 1 && (c->source_views = static_cast<int>(v), true); }},
    {"fixed", "0/1: the same `views` sources for every target, spread over the capture (the sparse-input protocol: views=3 sparse3, views=2 sparse2) instead of each target's nearest", [](double v, ViewConfig* c) { return IsSwitch(v) && (c->fixed_sources = v == 1, true); }},
    {"feature_scale", "(0, 4]: sources encoded at this multiple of their size", [](double v, ViewConfig* c) { return v > 0 && v <= 4 && (c->feature_scale = v, true); }},
    {"render_scale", "(0, 1]: rays at this fraction of the view's size, upsampled", [](double v, ViewConfig* c) { return v > 0 && v <= 1 && (c->render_scale = v, true); }},
    {"skip_unseen", "0/1: only samples some source sees are fused", [](double v, ViewConfig* c) { return IsSwitch(v) && (c->render.skip_unseen = v == 1, true); }},
    {"reuse_coarse", "0/1: the fine pass reuses the coarse samples' tokens and colours", [](double v, ViewConfig* c) { return IsSwitch(v) && (c->render.reuse_coarse = v == 1, true); }},
    {"empty_ray", "[0, 1): a ray whose coarse opacity is below this keeps its coarse result", [](double v, ViewConfig* c) { return v >= 0 && v < 1 && (c->render.empty_ray_opacity = v, true); }},
    {"termination", "[0, 1): the fine pass stops where the coarse transmittance falls below this", [](double v, ViewConfig* c) { return v >= 0 && v < 1 && (c->render.termination = v, true); }},
    {"threads", ">= 1: LibTorch threads", [](double v, ViewConfig* c) { return v >= 1 && (c->threads = static_cast<int>(v), true); }},
    {"chunk", ">= 1: rays per network call", [](double v, ViewConfig* c) { return v >= 1 && (c->chunk_rays = static_cast<int>(v), true); }},
    {"mirror", "0/1: also render the mirrored scene and average (twice the cost)", [](double v, ViewConfig* c) { return IsSwitch(v) && (c->mirror_average = v == 1, true); }},
    {"surface", ">= 0: samples in each pixel's surface interval (0: the weights' own sampling)", [](double v, ViewConfig* c) { return v >= 0 && (c->render.surface_samples = static_cast<int>(v), true); }},
    {"surface_context", ">= 0: more samples over the whole [near, far], sorted in", [](double v, ViewConfig* c) { return v >= 0 && (c->render.surface_context = static_cast<int>(v), true); }},
    {"surface_scale", "(0, 1): the coarse-to-fine guide pass on a grid of this fraction of the size", [](double v, ViewConfig* c) { return v > 0 && v < 1 && (c->guide.scale = v, true); }},
    {"surface_mass", "(0, 1): share of each ray's weight the interval may leave out", [](double v, ViewConfig* c) { return v > 0 && v < 1 && (c->guide.mass = v, true); }},
    {"surface_margin", ">= 0: the interval widened by this share of its width on each side", [](double v, ViewConfig* c) { return v >= 0 && (c->guide.margin = v, true); }},
    {"surface_smooth", ">= 0: pixels whose surface neighbours agree within this colour range keep their interpolation (0: off)", [](double v, ViewConfig* c) { return v >= 0 && (c->guide.smooth_colour = v, true); }},
    {"surface_empty", "0/1: pixels with no surface neighbour rendered from the context samples", [](double v, ViewConfig* c) { return IsSwitch(v) && (c->guide.render_empty = v == 1, true); }},
    {"bf16", "0/1: bf16 matrix products where the CPU has them", [](double v, ViewConfig* c) { return IsSwitch(v) && (c->render.bf16 = v == 1, true); }},
    {"fused", "0/1: the view fusion in its fused CPU kernel (1, the default) or in LibTorch's operations", [](double v, ViewConfig* c) { return IsSwitch(v) && (c->render.fused_kernels = v == 1, true); }},
};

const Key& FindKey(const std::string& name) {
  for (const Key& k : kKeys)
    if (name == k.name) return k;
  throw Error(Msg() << "bench: unknown key '" << name << "'");
}

std::vector<std::string> SplitOn(const std::string& text, char separator) {
  std::vector<std::string> parts;
  std::stringstream in(text);
  for (std::string part; std::getline(in, part, separator);)
    if (!part.empty()) parts.push_back(part);
  return parts;
}

double ParseNumber(const std::string& key, const std::string& value) {
  try {
    size_t used = 0;
    const double v = std::stod(value, &used);
    if (used == value.size()) return v;
  } catch (const std::exception&) {
  }
  throw Error(Msg() << "bench: '" << value << "' is not a number (key " << key << ")");
}

void Apply(const std::string& key, const std::string& value, ViewConfig* c) {
  if (!FindKey(key).apply(ParseNumber(key, value), c)) throw Error(Msg() << "bench: " << key << "=" << value << " is not a valid setting");
}

struct Point {
  Point(std::string label_, const ViewConfig& config_) : label(std::move(label_)), config(config_) {}
  std::string label;
  ViewConfig config;
  double psnr = 0, ssim = 0, seconds = 0, samples = 0, peak_mb = 0, steal = -1, matmul_gflops = 0;
  Profile profile;
};

// Peak resident memory while it lives, sampled every 20 ms from /proc/self/statm (the kernel's
// own peak counter, VmHWM, cannot be reset without privileges).
class PeakMemorySampler {
 public:
  PeakMemorySampler() : thread_([this] {
    while (!stop_) {
      peak_ = std::max(peak_.load(), ResidentMb());
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }) {}
  ~PeakMemorySampler() { Stop(); }
  double Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    return peak_;
  }

 private:
  static double ResidentMb() {
    std::ifstream in("/proc/self/statm");
    double size = 0, resident = 0;
    in >> size >> resident;
    return resident * static_cast<double>(sysconf(_SC_PAGESIZE)) / (1024.0 * 1024.0);
  }
  std::atomic<bool> stop_{false};
  std::atomic<double> peak_{0};
  std::thread thread_;
};

// The baseline first, then one point per --sweep value and per --config, in the order given.
std::vector<Point> Points(const BenchOptions& o, const ViewConfig& baseline) {
  std::vector<Point> points{Point("baseline", baseline)};
  for (const std::string& sweep : o.sweeps) {
    const size_t eq = sweep.find('=');
    const std::string key = sweep.substr(0, eq);
    FindKey(key);
    for (const std::string& value : SplitOn(sweep.substr(eq + 1), ',')) {
      Point p(key + "=" + value, baseline);
      Apply(key, value, &p.config);
      points.push_back(p);
    }
  }
  for (const std::string& config : o.configs) {
    Point p(config, baseline);
    for (const std::string& setting : SplitOn(config, ';')) {
      const size_t eq = setting.find('=');
      if (eq == std::string::npos) throw Error(Msg() << "--config '" << config << "': '" << setting << "' is not key=value");
      Apply(setting.substr(0, eq), setting.substr(eq + 1), &p.config);
    }
    points.push_back(p);
  }
  return points;
}

}  // namespace

std::string BenchKeysHelp() {
  std::ostringstream help;
  for (const Key& k : kKeys) help << "\n  " << k.name << " " << k.meaning;
  return help.str();
}

void BenchOptions::Check() const {
  if (scene.empty()) throw Error("missing --scene");
  if (!protocol.empty() && protocol != "llff" && protocol != "blender") throw Error(Msg() << "unknown protocol '" << protocol << "'");
  if (views < 1) throw Error("--views must be >= 1");
  for (const std::string& sweep : sweeps) {
    const size_t eq = sweep.find('=');
    if (eq == std::string::npos) throw Error(Msg() << "--sweep '" << sweep << "' is not key=v1,v2,...");
  }
  Points(*this, ViewConfig{});  // every key and value parsed: a bad one fails before anything loads
}

CpuTimes ParseCpuLine(const std::string& line) {
  std::istringstream in(line);
  std::string label;
  double field[8];
  if (!(in >> label) || label != "cpu") return {};
  for (double& f : field)
    if (!(in >> f)) return {};
  CpuTimes t;
  for (double f : field) t.total += f;
  t.steal = field[7];
  return t;
}

CpuTimes ReadCpuTimes() {
  std::ifstream stat("/proc/stat");
  std::string line;
  return std::getline(stat, line) ? ParseCpuLine(line) : CpuTimes{};
}

double StealShare(const CpuTimes& before, const CpuTimes& after) {
  const double total = after.total - before.total;
  if (before.total <= 0 || after.total <= 0 || total <= 0) return -1;
  return (after.steal - before.steal) / total;
}

namespace {

// Renders the scene's test views under the point's configuration: its means, memory and steal.
void Measure(Network& network, const ProtocolScene& scene, int threads, Point* p) {
  // Encoding is part of each point's time; the cache only shares it between the views of one point.
  FeatureCache cache;
  // The calibration figure, measured right before the point on the same threads.
  p->matmul_gflops = MatmulGflops();
  PeakMemorySampler memory;
  const CpuTimes cpu_before = ReadCpuTimes();
  for (int t : scene.test) {
    const ViewResult r = RenderTarget(network, scene.data, t, scene.Sources(t, p->config), p->config, &cache, &p->profile);
    p->psnr += r.psnr / scene.test.size();
    p->ssim += r.ssim / scene.test.size();
    p->seconds += r.seconds / scene.test.size();
    p->samples += r.samples_per_ray / scene.test.size();
  }
  p->peak_mb = memory.Stop();
  p->steal = StealShare(cpu_before, ReadCpuTimes());
  at::set_num_threads(threads);
  std::printf("bench: %-28s psnr %6.2f ssim %.3f %7.1f s/view %5.1f samples/ray, matmul %.0f GFLOP/s, CPU steal %s\n", p->label.c_str(),
              p->psnr, p->ssim, p->seconds, p->samples, p->matmul_gflops, p->steal < 0 ? "unknown" : (std::to_string(static_cast<int>(std::lround(100 * p->steal))) + " %").c_str());
  std::fflush(stdout);
}

}  // namespace

bool ParetoDominated(const std::vector<std::pair<double, double>>& points, size_t i) {
  constexpr double kSamePsnr = 1e-3;
  const auto [seconds, psnr] = points.at(i);
  for (size_t j = 0; j < points.size(); ++j) {
    const auto [other_seconds, other_psnr] = points[j];
    if (j != i && other_seconds <= seconds && other_psnr >= psnr - kSamePsnr && (other_seconds < seconds || other_psnr > psnr + kSamePsnr))
      return true;
  }
  return false;
}

namespace {

// bench.csv (with the speed-up and PSNR change against the first point and the Pareto flag),
// profile.csv and bench.png into `out`.
void WriteResults(const std::vector<Point>& points, const ProtocolScene& scene, const fs::path& out) {
  const Point& base = points.front();
  const double rays = static_cast<double>(scene.data.width()) * scene.data.height();
  std::ostringstream csv, profile;
  csv << "config,psnr,ssim,seconds_per_view,rays_per_second,samples_per_ray,peak_memory_mb,speedup,psnr_change,pareto,cpu_steal,matmul_gflops,seconds_per_view_at_100_gflops\n";
  profile << "config,part,seconds_per_view\n";
  PlotSeries all{"configurations", {}, {}, true}, front{"Pareto front", {}, {}, false};
  std::vector<std::pair<double, double>> front_points, seconds_psnr;
  for (const Point& p : points) seconds_psnr.emplace_back(p.seconds, p.psnr);
  for (size_t i = 0; i < points.size(); ++i) {
    const Point& p = points[i];
    const bool dominated = ParetoDominated(seconds_psnr, i);
    csv << '"' << p.label << "\"," << p.psnr << "," << p.ssim << "," << p.seconds << "," << rays / p.seconds << "," << p.samples << ","
        << p.peak_mb << "," << base.seconds / p.seconds << "," << p.psnr - base.psnr << "," << (dominated ? 0 : 1) << ",";
    if (p.steal >= 0) csv << p.steal;
    csv << "," << p.matmul_gflops << "," << p.seconds * p.matmul_gflops / 100 << "\n";
    for (const auto& [part, seconds] : p.profile) profile << '"' << p.label << "\"," << part << "," << seconds / scene.test.size() << "\n";
    all.x.push_back(p.seconds);
    all.y.push_back(p.psnr);
    if (!dominated) front_points.emplace_back(p.seconds, p.psnr);
  }
  std::sort(front_points.begin(), front_points.end());
  for (const auto& [x, y] : front_points) front.x.push_back(x), front.y.push_back(y);
  fs::create_directories(out);
  WriteFileAtomic(out / "bench.csv", csv.str());
  WriteFileAtomic(out / "profile.csv", profile.str());
  PlotToPng(out / "bench.png", "speed against error: " + scene.data.name, "seconds per view", "PSNR (dB)", {all, front});
}

}  // namespace

std::string Bench(const BenchOptions& o) {
  const std::string protocol = !o.protocol.empty() ? o.protocol : fs::exists(fs::path(o.scene) / "poses_bounds.npy") ? "llff" : "blender";
  const std::string weights = LocateWeights(o.checkpoint);
  const Checkpoint checkpoint = LoadCheckpoint(weights);
  Network network = NetworkFromCheckpoint(checkpoint, weights);
  network->eval();
  ProtocolScene scene = LoadProtocolScene(o.scene, protocol);
  if (static_cast<int>(scene.test.size()) > o.views) scene.test.resize(o.views);

  ViewConfig baseline;
  baseline.render.coarse_samples = checkpoint.config.coarse_samples;
  baseline.render.fine_samples = checkpoint.config.fine_samples;
  baseline.render.inverse_depth = scene.llff;
  baseline.threads = at::get_num_threads();
  std::vector<Point> points = Points(o, baseline);
  for (const Point& p : points)  // a scene too small for a point's fixed sources fails before any is measured
    if (p.config.fixed_sources) scene.FixedSources(p.config.source_views);
  {
    // Warm-up: the first render of a process pays for page faults and allocator growth.
    FeatureCache cache;
    ViewConfig warm = baseline;
    warm.render_scale = 0.25;
    RenderTarget(network, scene.data, scene.test.front(), scene.SourcesFor(scene.test.front()), warm, &cache);
  }
  for (Point& p : points) Measure(network, scene, baseline.threads, &p);
  const fs::path out = o.out.empty() ? fs::path("bench") / scene.data.name : fs::path(o.out);
  WriteResults(points, scene, out);
  return out.string();
}

}  // namespace sparsenvs
