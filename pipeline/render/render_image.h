#pragma once
// Whole images from the network, in chunks of rays (source features computed once by the caller).
#include <functional>
#include <opencv2/core.hpp>

#include "model/renderer.h"
#include "pipeline/render/tensor_bridge.h"

namespace sparsenvs {

struct RenderedImage {
  cv::Mat rgb;      // CV_32FC3 RGB
  cv::Mat depth;    // CV_32F expected depth
  cv::Mat opacity;  // CV_32F
  double samples_per_ray = 0;  // samples the network fused per ray, averaged over the image
  double guided_share = 0;     // with a surface guide: the share of pixels rendered inside their interval
};

// How RenderOptions::surface_samples finds each pixel's surface interval (RenderImage).
struct SurfaceGuide {
  double scale = 0.25;         // the coarse-to-fine pass runs on a grid of this fraction of the size
  double mass = 0.02;          // its interval leaves out this share of each ray's weight
  double margin = 0.1;         // widened by this share of its width (+ margin x 1 % of far - near) on each side
  double empty_opacity = 0.05; // low-resolution rays below this opacity hold no surface
  // A pixel whose four low-resolution neighbours are all empty: false, their interpolated result;
  // true, rendered with the surface_context samples over its whole ray (no fine pass), so that
  // parts thinner than the grid's spacing that no low-resolution ray hit are not lost.
  bool render_empty = false;
  // > 0: a pixel whose four low-resolution neighbours all hold a surface, their colours within
  // this range of each other (every channel, colours in [0, 1]) and their depths within
  // smooth_depth of their mean, and so every pixel within one grid spacing of it, keeps their
  // interpolated result instead of its own rays: flat, evenly coloured parts of the view are not
  // rendered twice. 0: every surface pixel is rendered.
  double smooth_colour = 0;
  double smooth_depth = 0.02;
};

// Rays are rendered in tiles of `chunk_rays`, fewer when the tile would not fit in half of the
// free memory (a notice says so), halved again when an allocation fails anyway.
// Throws sparsenvs::Error for negative counts or a scale outside (0, 1). With samples 0 (the weights'
// own sampling) the context count is not used, so that `--surface-samples 0` alone turns it off.
void CheckSurfaceSampling(int samples, int context, double scale);
// Throws sparsenvs::Error for a coarse count other than 0 (the weights') or >= 2, or a fine count below -1 (the weights').
void CheckSampleCounts(int coarse, int fine);

// With options.surface_samples > 0, pixels are sampled only where `guide`'s low-resolution pass puts
// the surface (RenderGuided in render_image.cc).
RenderedImage RenderImage(Network& network, const SourceViews& sources, const CameraTensors& camera, int width, int height, double near,
                          double far, const RenderOptions& options, int chunk_rays,
                          const std::function<void(double)>& progress = {}, const SurfaceGuide& guide = {});

// `straight` becomes the mean of itself and `mirrored`, the same view rendered in the mirrored scene
// (MirroredView), flipped back: column j of the mirror's render is column width - 1 - j.
void AverageWithMirrored(RenderedImage* straight, const RenderedImage& mirrored);

constexpr int kMinChunkRays = 16;
// MemAvailable from /proc/meminfo in bytes (-1 where unknown).
int64_t AvailableMemoryBytes();
// Peak bytes one ray of a render chunk holds (an upper estimate from measurement).
int64_t RenderBytesPerRay(const RenderOptions& options, int source_views);
// The chunk to use: `requested`, or fewer so that the chunk fits in half of `available_bytes`.
int ChunkForMemory(int requested, int64_t bytes_per_ray, int64_t available_bytes);

// Depth as a colour image (turbo map of inverse depth between near and far), CV_32FC3 RGB.
cv::Mat ColouriseDepth(const cv::Mat& depth, double near, double far);

}  // namespace sparsenvs
