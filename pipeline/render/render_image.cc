#include "pipeline/render/render_image.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <mutex>
#include <tuple>
#include <opencv2/imgproc.hpp>

#include "io/check.h"
#include "model/bilinear.h"

namespace sparsenvs {

namespace {

bool IsOutOfMemory(const std::exception& e) {
  const std::string what = e.what();
  return what.find("can't allocate memory") != std::string::npos || what.find("bad_alloc") != std::string::npos ||
         what.find("std::bad_alloc") != std::string::npos;
}

}  // namespace

void AverageWithMirrored(RenderedImage* straight, const RenderedImage& mirrored) {
  auto average = [](cv::Mat& a, const cv::Mat& b) {
    cv::Mat flipped;
    cv::flip(b, flipped, 1);
    a = 0.5 * (a + flipped);
  };
  average(straight->rgb, mirrored.rgb);
  average(straight->depth, mirrored.depth);
  average(straight->opacity, mirrored.opacity);
  straight->samples_per_ray = 0.5 * (straight->samples_per_ray + mirrored.samples_per_ray);
}

void CheckSampleCounts(int coarse, int fine) {
  if (coarse < 0 || coarse == 1) throw Error(Msg() << "--coarse-samples must be 0 (the weights') or at least 2, got " << coarse);
  if (fine < -1) throw Error(Msg() << "--fine-samples must be -1 (the weights'), 0 (no fine pass) or more, got " << fine);
}

void CheckSurfaceSampling(int samples, int context, double scale) {
  if (samples < 0 || context < 0) throw Error("--surface-samples and --surface-context must be >= 0");
  if (!(scale > 0 && scale < 1)) throw Error("--surface-scale must be in (0, 1)");
}

int64_t AvailableMemoryBytes() {
  std::ifstream meminfo("/proc/meminfo");
  std::string key;
  int64_t kib = 0;
  std::string unit;
  while (meminfo >> key >> kib >> unit)
    if (key == "MemAvailable:") return kib * 1024;
  return -1;
}

int64_t RenderBytesPerRay(const RenderOptions& options, int source_views) {
  // Measured: 1024-ray chunks of 32 + 32 samples from 3 views peak near 3 GB (bench profile), i.e.
  // ~16 kB per sample and source view; taken as linear in both.
  const int64_t samples = options.coarse_samples + std::max(0, options.fine_samples);
  return 16'000 * std::max<int64_t>(samples, 1) * std::max(source_views, 1);
}

int ChunkForMemory(int requested, int64_t bytes_per_ray, int64_t available_bytes) {
  if (available_bytes <= 0) return requested;
  const int64_t fits = available_bytes / 2 / std::max<int64_t>(bytes_per_ray, 1);  // half of what is free
  return static_cast<int>(std::clamp<int64_t>(fits, kMinChunkRays, requested));
}

namespace {

// Rays through `pixels` [P,2] (with their surface intervals [P] where defined), rendered in tiles.
struct PixelResults {
  torch::Tensor rgb, depth, opacity;     // [P,3], [P], [P]
  torch::Tensor interval_near, interval_far;  // [P], with RenderOptions::interval_mass
  double samples_per_ray = 0;
};

// Tiles are rendered one per thread, each tile's operations on that thread alone: the network's
// operations are small (D = 32) and a second thread inside one tile adds about 1.15x, where two
// tiles at once keep both cores busy (docs/benchmarks.md). A shared generator (jittered samples)
// would make the result depend on the order of the tiles: one thread then.
int TileWorkers(const RenderOptions& options) { return options.generator ? 1 : std::max(1, at::get_num_threads()); }

// chunk_rays, unless tiles that large (one per worker) would not fit in half the free memory:
// smaller tiles up front instead of failing.
int TileSize(const RenderOptions& options, int64_t source_views, int workers, int chunk_rays) {
  const int64_t bytes_per_ray = RenderBytesPerRay(options, static_cast<int>(source_views)) * workers;
  const int chunk = ChunkForMemory(chunk_rays, bytes_per_ray, AvailableMemoryBytes());
  if (chunk < chunk_rays)
    std::fprintf(stderr, "render: notice: %d-ray tiles on %d threads would need %.1f GB; rendering %d rays per tile\n", chunk_rays,
                 workers, chunk_rays * static_cast<double>(bytes_per_ray) / 1e9, chunk);
  return chunk;
}

// The rays through `pixels`, rendered a range at a time into one PixelResults.
class PixelTiles {
 public:
  PixelTiles(Network& network, const SourceViews& views, const CameraTensors& camera, const torch::Tensor& pixels,
             const torch::Tensor& surface_near, const torch::Tensor& surface_far, double near, double far, const RenderOptions& options,
             const std::function<void(double)>& progress)
      : network_(network), views_(views), camera_(camera), pixels_(pixels), surface_near_(surface_near), surface_far_(surface_far),
        near_(near), far_(far), options_(options), progress_(progress), total_(pixels.size(0)) {
    result_.rgb = torch::empty({total_, 3}), result_.depth = torch::empty({total_}), result_.opacity = torch::empty({total_});
    if (options.interval_mass > 0) result_.interval_near = torch::empty({total_}), result_.interval_far = torch::empty({total_});
  }
  int64_t total() const { return total_; }

  // Renders rays [start, start + n); returns their samples per ray. Safe on several threads at once
  // (disjoint ranges).
  double Render(int64_t start, int64_t n) {
    RayBatch rays = PixelRays(camera_, pixels_.narrow(0, start, n), near_, far_);
    if (surface_near_.defined()) rays.surface_near = surface_near_.narrow(0, start, n), rays.surface_far = surface_far_.narrow(0, start, n);
    const RenderOutput out = RenderRays(network_, views_, rays, options_);
    const CompositeOutput& best = out.best();
    result_.rgb.narrow(0, start, n).copy_(best.rgb.clamp(0, 1));
    result_.depth.narrow(0, start, n).copy_(best.depth);
    result_.opacity.narrow(0, start, n).copy_(best.opacity);
    if (result_.interval_near.defined())
      result_.interval_near.narrow(0, start, n).copy_(out.interval_near), result_.interval_far.narrow(0, start, n).copy_(out.interval_far);
    if (progress_) {
      const std::lock_guard<std::mutex> lock(progress_mutex_);
      rendered_ += n;
      progress_(static_cast<double>(rendered_) / static_cast<double>(total_));
    }
    return out.samples_per_ray;
  }

  PixelResults Done(double samples_per_ray) {
    result_.samples_per_ray = samples_per_ray;
    return result_;
  }

 private:
  Network& network_;
  const SourceViews& views_;
  const CameraTensors& camera_;
  const torch::Tensor &pixels_, &surface_near_, &surface_far_;
  const double near_, far_;
  const RenderOptions& options_;
  const std::function<void(double)>& progress_;
  const int64_t total_;
  PixelResults result_;
  std::mutex progress_mutex_;
  int64_t rendered_ = 0;
};

// Each of `workers` threads takes the next tile until none is left (inside at::parallel_for,
// LibTorch runs the tile's own operations on the calling thread). After an allocation fails no
// thread takes a further tile. Returns each tile's samples per ray, -1 for a tile not rendered.
std::vector<double> RenderTilesInParallel(PixelTiles& tiles, int64_t chunk, int workers) {
  const int64_t count = (tiles.total() + chunk - 1) / chunk;
  std::vector<double> samples(count, -1);
  std::atomic<int64_t> next{0};
  std::atomic<bool> stop{false};
  at::parallel_for(0, workers, 1, [&](int64_t, int64_t) {
    torch::NoGradGuard worker_no_grad;  // grad mode is per thread
    for (int64_t t; !stop && (t = next++) < count;) {
      const int64_t start = t * chunk;
      try {
        samples[t] = tiles.Render(start, std::min<int64_t>(chunk, tiles.total() - start));
      } catch (const std::exception& e) {
        stop = true;
        if (!IsOutOfMemory(e)) throw;
      }
    }
  });
  return samples;
}

// The tiles left when an allocation failed, on this thread alone, halving the tile until it fits.
// Returns the samples of all rays (rendered before or here).
double RenderLeftOverTiles(PixelTiles& tiles, const std::vector<double>& tile_samples, int64_t chunk) {
  double samples = 0;
  int64_t part = chunk;
  bool noticed = false;
  for (int64_t t = 0; t < static_cast<int64_t>(tile_samples.size()); ++t) {
    const int64_t tile_start = t * chunk, tile_end = std::min<int64_t>(tile_start + chunk, tiles.total());
    if (tile_samples[t] >= 0) {
      samples += tile_samples[t] * static_cast<double>(tile_end - tile_start);
      continue;
    }
    if (!noticed) std::fprintf(stderr, "render: notice: out of memory; rendering the rest one tile at a time\n");
    noticed = true;
    for (int64_t start = tile_start; start < tile_end;) {
      const int64_t n = std::min<int64_t>(part, tile_end - start);
      try {
        samples += tiles.Render(start, n) * static_cast<double>(n);
        start += n;
      } catch (const std::exception& e) {
        if (!IsOutOfMemory(e) || part <= kMinChunkRays) throw;
        part = std::max<int64_t>(kMinChunkRays, part / 2);
        std::fprintf(stderr, "render: notice: out of memory; retrying with %lld-ray tiles\n", static_cast<long long>(part));
      }
    }
  }
  return samples;
}

PixelResults RenderPixels(Network& network, const SourceViews& views, const CameraTensors& camera, const torch::Tensor& pixels,
                          const torch::Tensor& surface_near, const torch::Tensor& surface_far, double near, double far,
                          const RenderOptions& options, int chunk_rays, const std::function<void(double)>& progress) {
  PixelTiles tiles(network, views, camera, pixels, surface_near, surface_far, near, far, options, progress);
  if (tiles.total() == 0) return tiles.Done(0);
  const int workers = TileWorkers(options);
  const int64_t chunk = TileSize(options, views.num_views(), workers, chunk_rays);
  const std::vector<double> tile_samples = RenderTilesInParallel(tiles, chunk, workers);
  return tiles.Done(RenderLeftOverTiles(tiles, tile_samples, chunk) / static_cast<double>(tiles.total()));
}

cv::Mat FloatImage(const torch::Tensor& values, int width, int height) {
  cv::Mat m(height, width, CV_32F);
  std::memcpy(m.data, values.contiguous().data_ptr<float>(), static_cast<size_t>(width) * height * sizeof(float));
  return m;
}

// The camera's intrinsics for an image scaled from width x height to w x h (pixel centres at +0.5:
// continuous coordinates scale as they are).
CameraTensors ScaledCamera(const CameraTensors& camera, int width, int height, int w, int h) {
  CameraTensors scaled = camera;
  scaled.intrinsics = camera.intrinsics.clone();
  scaled.intrinsics[0] *= static_cast<double>(w) / width;
  scaled.intrinsics[1] *= static_cast<double>(h) / height;
  scaled.intrinsics[2][2] = 1;
  return scaled;
}

// Sampling where the surface is (RenderOptions::surface_samples): the whole coarse-to-fine render on a
// grid `surface_scale` of the size gives each low-resolution ray the interval holding its weight;
// a pixel takes the union of its 2 x 2 nearest low-resolution rays' intervals (wide where they
// disagree: edges), widened by a margin, and is rendered with surface_samples samples inside it. A
// pixel whose four neighbours are all (nearly) empty takes their interpolated result instead.
RenderedImage RenderGuided(Network& network, const SourceViews& views, const CameraTensors& camera, int width, int height, double near,
                           double far, const RenderOptions& options, const SurfaceGuide& guide, int chunk_rays,
                           const std::function<void(double)>& progress) {
  const int lw = std::max(2, static_cast<int>(std::lround(width * guide.scale)));
  const int lh = std::max(2, static_cast<int>(std::lround(height * guide.scale)));
  RenderOptions low_options = options;
  low_options.surface_samples = 0;
  low_options.interval_mass = guide.mass;
  const double low_share = static_cast<double>(lw) * lh / (static_cast<double>(lw) * lh + static_cast<double>(width) * height);
  std::function<void(double)> low_progress, full_progress;
  if (progress) {
    low_progress = [&](double f) { progress(low_share * f); };
    full_progress = [&](double f) { progress(low_share + (1 - low_share) * f); };
  }
  const PixelResults low = RenderPixels(network, views, ScaledCamera(camera, width, height, lw, lh), AllPixels(lw, lh), {}, {}, near, far,
                                        low_options, chunk_rays, low_progress);
  // Each pixel's 2 x 2 low-resolution neighbours (bilinear footprint, clamped at the borders).
  const torch::Tensor u = ((torch::arange(width, torch::kFloat) + 0.5) * (static_cast<double>(lw) / width) - 0.5).clamp(0, lw - 1);
  const torch::Tensor v = ((torch::arange(height, torch::kFloat) + 0.5) * (static_cast<double>(lh) / height) - 0.5).clamp(0, lh - 1);
  const torch::Tensor u0 = u.floor().to(torch::kLong), v0 = v.floor().to(torch::kLong);
  const torch::Tensor u1 = (u0 + 1).clamp_max(lw - 1), v1 = (v0 + 1).clamp_max(lh - 1);
  const torch::Tensor low_opacity = low.opacity.view({lh, lw}), low_near = low.interval_near.view({lh, lw}),
                      low_far = low.interval_far.view({lh, lw});
  auto gather = [&](const torch::Tensor& map, const torch::Tensor& rows, const torch::Tensor& cols) {
    return map.index({rows.unsqueeze(1), cols.unsqueeze(0)});  // [H,W]
  };
  torch::Tensor any_surface = torch::zeros({height, width}, torch::kBool), all_surface = torch::ones({height, width}, torch::kBool);
  torch::Tensor lo = torch::full({height, width}, std::numeric_limits<float>::infinity());
  torch::Tensor hi = torch::full({height, width}, -std::numeric_limits<float>::infinity());
  // The neighbours' colour and depth ranges, for smooth_colour.
  const torch::Tensor low_rgb_map = low.rgb.view({lh, lw, 3}), low_depth = low.depth.view({lh, lw});
  torch::Tensor rgb_min = torch::full({height, width, 3}, std::numeric_limits<float>::infinity()), rgb_max = -rgb_min;
  torch::Tensor depth_min = torch::full({height, width}, std::numeric_limits<float>::infinity()), depth_max = -depth_min;
  for (const auto& rows : {v0, v1})
    for (const auto& cols : {u0, u1}) {
      const torch::Tensor seen = gather(low_opacity, rows, cols) >= guide.empty_opacity;
      any_surface = any_surface | seen;
      all_surface = all_surface & seen;
      lo = torch::where(seen, torch::minimum(lo, gather(low_near, rows, cols)), lo);
      hi = torch::where(seen, torch::maximum(hi, gather(low_far, rows, cols)), hi);
      if (guide.smooth_colour > 0) {
        const torch::Tensor rgb = gather(low_rgb_map, rows, cols), depth = gather(low_depth, rows, cols);  // [H,W,3], [H,W]
        rgb_min = torch::minimum(rgb_min, rgb), rgb_max = torch::maximum(rgb_max, rgb);
        depth_min = torch::minimum(depth_min, depth), depth_max = torch::maximum(depth_max, depth);
      }
    }
  torch::Tensor render_here = any_surface;
  if (guide.smooth_colour > 0) {
    const torch::Tensor smooth = all_surface & ((rgb_max - rgb_min).amax(-1) <= guide.smooth_colour) &
                                 (depth_max - depth_min <= guide.smooth_depth * 0.5 * (depth_max + depth_min));
    // Widened by one grid spacing: a part thinner than the spacing may lie between four agreeing
    // neighbours, so a pixel is interpolated only when every pixel within a spacing of it is.
    const int64_t radius = static_cast<int64_t>(std::ceil(1 / guide.scale));
    const torch::Tensor rough = torch::max_pool2d(smooth.logical_not().to(torch::kFloat).view({1, 1, height, width}), {2 * radius + 1, 2 * radius + 1},
                                                  {1, 1}, {radius, radius})
                                    .view({height, width}) > 0;
    render_here = any_surface & rough;
  }
  std::tie(lo, hi) = WidenedInterval(lo, hi, near, far, guide.margin);
  // The low-resolution result, interpolated, for every pixel; the surface pixels rendered over it.
  RenderedImage image;
  cv::Mat low_rgb = TensorToImage(low.rgb.view({lh, lw, 3}));
  cv::resize(low_rgb, image.rgb, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
  cv::resize(FloatImage(low.depth, lw, lh), image.depth, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
  cv::resize(FloatImage(low.opacity, lw, lh), image.opacity, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
  const torch::Tensor index = render_here.view({-1}).nonzero().squeeze(1);
  const PixelResults full = RenderPixels(network, views, camera, AllPixels(width, height).index_select(0, index), lo.view({-1}).index_select(0, index),
                                         hi.view({-1}).index_select(0, index), near, far, options, chunk_rays, full_progress);
  auto paste = [&](const torch::Tensor& where, const PixelResults& r) {
    const int64_t* at = where.data_ptr<int64_t>();
    const auto rgb = r.rgb.accessor<float, 2>();
    const auto depth = r.depth.accessor<float, 1>(), opacity = r.opacity.accessor<float, 1>();
    for (int64_t k = 0; k < where.size(0); ++k) {
      const int row = static_cast<int>(at[k] / width), col = static_cast<int>(at[k] % width);
      image.rgb.at<cv::Vec3f>(row, col) = cv::Vec3f(rgb[k][0], rgb[k][1], rgb[k][2]);
      image.depth.at<float>(row, col) = depth[k];
      image.opacity.at<float>(row, col) = opacity[k];
    }
  };
  paste(index, full);
  const double pixels = static_cast<double>(width) * height;
  double samples = low.samples_per_ray * lw * lh + full.samples_per_ray * static_cast<double>(index.size(0));
  if (guide.render_empty && options.surface_context > 0) {
    const torch::Tensor empty = any_surface.logical_not().view({-1}).nonzero().squeeze(1);
    RenderOptions context = options;
    context.surface_samples = 0;
    context.coarse_samples = options.surface_context;
    context.fine_samples = 0;
    const PixelResults r = RenderPixels(network, views, camera, AllPixels(width, height).index_select(0, empty), {}, {}, near, far, context,
                                        chunk_rays, {});
    paste(empty, r);
    samples += r.samples_per_ray * static_cast<double>(empty.size(0));
  }
  image.samples_per_ray = samples / pixels;
  image.guided_share = static_cast<double>(index.size(0)) / pixels;
  return image;
}

}  // namespace

RenderedImage RenderImage(Network& network, const SourceViews& sources, const CameraTensors& camera, int width, int height, double near,
                          double far, const RenderOptions& options, int chunk_rays, const std::function<void(double)>& progress,
                          const SurfaceGuide& guide) {
  torch::NoGradGuard no_grad;
  // Every tile looks up the same maps: read them channels-last (model/bilinear.h).
  SourceViews views = sources;
  views.features = ChannelsLastForLookup(sources.features);
  views.images = ChannelsLastForLookup(sources.images);
  if (options.surface_samples > 0) return RenderGuided(network, views, camera, width, height, near, far, options, guide, chunk_rays, progress);
  const PixelResults r = RenderPixels(network, views, camera, AllPixels(width, height), {}, {}, near, far, options, chunk_rays, progress);
  RenderedImage image;
  image.samples_per_ray = r.samples_per_ray;
  image.rgb = TensorToImage(r.rgb.view({height, width, 3}));
  image.depth = FloatImage(r.depth, width, height);
  image.opacity = FloatImage(r.opacity, width, height);
  return image;
}

cv::Mat ColouriseDepth(const cv::Mat& depth, double near, double far) {
  cv::Mat inverse(depth.size(), CV_8U);
  depth.forEach<float>([&](const float& d, const int* pos) {
    const double t = d > 0 ? (1.0 / d - 1.0 / far) / (1.0 / near - 1.0 / far) : 0.0;
    inverse.at<uint8_t>(pos[0], pos[1]) = static_cast<uint8_t>(std::clamp(t, 0.0, 1.0) * 255);
  });
  cv::Mat bgr, rgb;
  cv::applyColorMap(inverse, bgr, cv::COLORMAP_TURBO);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  rgb.convertTo(rgb, CV_32FC3, 1.0 / 255);
  return rgb;
}

}  // namespace sparsenvs
