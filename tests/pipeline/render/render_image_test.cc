// Rendering in tiles: tiles of rays shrink to fit in half of the free memory.
#include "pipeline/render/render_image.h"

#include <gtest/gtest.h>

namespace sparsenvs {
namespace {

// Tiles of rays fit in half of the free memory; the per-ray figure is the bench's measurement
// (4096-ray tiles of 32 + 32 samples from 3 views held about 12 GB, i.e. ~2.9 MB per ray).
TEST(RenderImageTest, RenderTilesShrinkToFitInHalfTheFreeMemory) {
  RenderOptions o;
  o.coarse_samples = 32, o.fine_samples = 32;
  const int64_t per_ray = RenderBytesPerRay(o, 3);
  EXPECT_NEAR(per_ray / 12e9 * 4096, 1.0, 0.1);
  EXPECT_EQ(ChunkForMemory(1024, per_ray, int64_t{64} << 30), 1024);  // plenty free: as asked
  EXPECT_EQ(ChunkForMemory(1024, per_ray, int64_t{1} << 30), static_cast<int>((int64_t{1} << 29) / per_ray));
  EXPECT_EQ(ChunkForMemory(1024, per_ray, 1000), kMinChunkRays);       // never below the floor
  EXPECT_EQ(ChunkForMemory(1024, per_ray, -1), 1024);                  // unknown: as asked
  EXPECT_GT(AvailableMemoryBytes(), 0);
}

}  // namespace
}  // namespace sparsenvs
