#include "pipeline/render/render_image.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <mutex>
#include <opencv2/imgproc.hpp>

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

RenderedImage RenderImage(Network& network, const SourceViews& sources, const CameraTensors& camera, int width, int height, double near,
                          double far, const RenderOptions& options, int chunk_rays, const std::function<void(double)>& progress) {
  torch::NoGradGuard no_grad;
  // Every tile looks up the same maps: read them channels-last (model/bilinear.h).
  SourceViews views = sources;
  views.features = ChannelsLastForLookup(sources.features);
  views.images = ChannelsLastForLookup(sources.images);
  const torch::Tensor pixels = AllPixels(width, height);
  const int64_t total = pixels.size(0);
  torch::Tensor rgb = torch::empty({total, 3}), depth = torch::empty({total}), opacity = torch::empty({total});
  // Tiles are rendered one per thread, each tile's operations on that thread alone: the network's
  // operations are small (D = 32) and a second thread inside one tile adds about 1.15x, where two
  // tiles at once keep both cores busy (docs/benchmarks.md). A shared generator (jittered samples)
  // would make the result depend on the order of the tiles: one thread then.
  const int workers = options.generator ? 1 : std::max(1, at::get_num_threads());
  // Smaller tiles instead of failing: tiles that would not fit in half the free memory (one per
  // thread) are shrunk up front, and the tiles left when an allocation fails anyway are rendered
  // below on this thread alone, halving the tile until it fits.
  const int64_t bytes_per_ray = RenderBytesPerRay(options, static_cast<int>(views.num_views())) * workers;
  int chunk = ChunkForMemory(chunk_rays, bytes_per_ray, AvailableMemoryBytes());
  if (chunk < chunk_rays)
    std::fprintf(stderr, "render: notice: %d-ray tiles on %d threads would need %.1f GB; rendering %d rays per tile\n", chunk_rays,
                 workers, chunk_rays * static_cast<double>(bytes_per_ray) / 1e9, chunk);
  const int64_t tiles = (total + chunk - 1) / chunk;
  std::vector<double> tile_samples(tiles, -1);  // samples per ray of each tile; -1: not rendered
  std::mutex progress_mutex;
  int64_t rendered = 0;
  auto render_tile = [&](int64_t start, int64_t n) {
    const RenderOutput out = RenderRays(network, views, PixelRays(camera, pixels.narrow(0, start, n), near, far), options);
    const CompositeOutput& best = out.best();
    rgb.narrow(0, start, n).copy_(best.rgb.clamp(0, 1));
    depth.narrow(0, start, n).copy_(best.depth);
    opacity.narrow(0, start, n).copy_(best.opacity);
    if (progress) {
      const std::lock_guard<std::mutex> lock(progress_mutex);
      rendered += n;
      progress(static_cast<double>(rendered) / static_cast<double>(total));
    }
    return out.samples_per_ray;
  };
  std::atomic<int64_t> next{0};
  std::atomic<bool> stop{false};  // an allocation failed or a tile threw: take no further tiles
  // Each worker takes the next tile until none is left. Inside at::parallel_for, LibTorch runs the
  // tile's own operations on the calling thread.
  at::parallel_for(0, workers, 1, [&](int64_t, int64_t) {
    torch::NoGradGuard worker_no_grad;  // grad mode is per thread
    for (int64_t t; !stop && (t = next++) < tiles;) {
      const int64_t start = t * chunk;
      try {
        tile_samples[t] = render_tile(start, std::min<int64_t>(chunk, total - start));
      } catch (const std::exception& e) {
        stop = true;
        if (!IsOutOfMemory(e)) throw;
      }
    }
  });
  double samples = 0;
  int64_t part = chunk;
  bool noticed = false;
  for (int64_t t = 0; t < tiles; ++t) {
    const int64_t tile_start = t * chunk, tile_end = std::min<int64_t>(tile_start + chunk, total);
    if (tile_samples[t] >= 0) {
      samples += tile_samples[t] * static_cast<double>(tile_end - tile_start);
      continue;
    }
    if (!noticed) std::fprintf(stderr, "render: notice: out of memory; rendering the rest one tile at a time\n");
    noticed = true;
    for (int64_t start = tile_start; start < tile_end;) {
      const int64_t n = std::min<int64_t>(part, tile_end - start);
      try {
        samples += render_tile(start, n) * static_cast<double>(n);
        start += n;
      } catch (const std::exception& e) {
        if (!IsOutOfMemory(e) || part <= kMinChunkRays) throw;
        part = std::max<int64_t>(kMinChunkRays, part / 2);
        std::fprintf(stderr, "render: notice: out of memory; retrying with %lld-ray tiles\n", static_cast<long long>(part));
      }
    }
  }
  RenderedImage image;
  image.samples_per_ray = samples / static_cast<double>(total);
  image.rgb = TensorToImage(rgb.view({height, width, 3}));
  image.depth = cv::Mat(height, width, CV_32F);
  image.opacity = cv::Mat(height, width, CV_32F);
  std::memcpy(image.depth.data, depth.contiguous().data_ptr<float>(), total * sizeof(float));
  std::memcpy(image.opacity.data, opacity.contiguous().data_ptr<float>(), total * sizeof(float));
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
