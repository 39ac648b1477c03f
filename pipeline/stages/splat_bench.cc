#include "pipeline/stages/splat_bench.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <sstream>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/workspace.h"
#include "model/blas.h"
#include "pipeline/render/checkpoint.h"
#include "pipeline/stages/splat_fit.h"
#include "pipeline/stages/splat_views.h"
#include "pipeline/stages/stage_inputs.h"

namespace sparsenvs {
namespace fs = std::filesystem;

void SplatBenchOptions::Check() const {
  if (workspace.empty()) throw Error("missing --workspace");
  if (repeats < 1) throw Error("--repeats must be at least 1");
}

namespace {

template <typename F>
double MedianMs(int repeats, F&& f) {
  std::vector<double> ms;
  for (int r = 0; r < repeats; ++r) {
    const auto start = std::chrono::steady_clock::now();
    f();
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
  }
  std::nth_element(ms.begin(), ms.begin() + ms.size() / 2, ms.end());
  return ms[ms.size() / 2];
}

const char* IsaName(FusionIsa isa) { return isa == FusionIsa::kAvx512 ? "avx512" : isa == FusionIsa::kAvx2 ? "avx2" : "baseline"; }

}  // namespace

std::string BenchSplats(const SplatBenchOptions& o) {
  const Workspace ws(o.workspace);
  const fs::path path = ws.SplatsPath();
  if (!fs::exists(path)) throw Error(Msg() << path.string() << ": no splats; run `sparsenvs finetune --workspace " << o.workspace << " --method splats`");
  const Splats splats = GetSplatState(LoadCheckpoint(path), path.string()).splats;
  const InferRecord infer = RequireInfer(ws, "bench-splats");
  const TrainingScene scene = WorkspaceScene(ws, infer.resolution);
  const std::vector<int> train = ViewsOfSplit(scene, "train");
  if (train.empty()) throw Error(Msg() << ws.CamerasPath().string() << ": no source view to take the camera from");
  const TrainingView& view = scene.views[train.front()];
  const double near = 0.5 * RayRange(view).first;
  std::ostringstream csv;
  csv << "size,isa,splats,threads,forward_ms,frames_per_second,forward_backward_ms,raster_mb,matmul_gflops\n";
  for (int longest : {504, 1008}) {
    const double scale = static_cast<double>(longest) / std::max(view.camera.width, view.camera.height);
    const Camera camera = view.camera.Scaled(static_cast<int>(std::lround(view.camera.width * scale)), static_cast<int>(std::lround(view.camera.height * scale)));
    const SplatCamera cam = ToSplatCamera(camera, view.cam_from_world, near);
    for (FusionIsa isa : IsasThisCpuRuns()) {
      const double gflops = MatmulGflops();
      Rasterize(splats, cam, {0, 0, 0}, nullptr, isa);  // warm
      const double forward = MedianMs(o.repeats, [&] { Rasterize(splats, cam, {0, 0, 0}, nullptr, isa); });
      RasterState state;
      size_t bytes = 0;
      const std::vector<float> grad(3 * static_cast<size_t>(cam.width) * cam.height, 1e-6f);
      const double both = MedianMs(o.repeats, [&] {
        Rasterize(splats, cam, {0, 0, 0}, &state, isa);
        SplatGrads grads;
        RasterizeBackward(splats, state, grad, {}, &grads, nullptr, isa);
      });
      bytes = state.tile_splats.size() * (sizeof(int) + 10 * sizeof(float)) + state.last.size() * 8 + 17 * sizeof(float) * splats.size();
      char row[256];
      std::snprintf(row, sizeof row, "%dx%d,%s,%zu,%d,%.2f,%.2f,%.2f,%.1f,%.1f\n", cam.width, cam.height, IsaName(isa), splats.size(),
                    at::get_num_threads(), forward, 1000 / forward, both, bytes / 1e6, gflops);
      csv << row;
      std::printf("bench-splats: %s", row);
    }
  }
  const fs::path out = o.out.empty() ? ws.root() / "bench" / "splats.csv" : fs::path(o.out);
  fs::create_directories(out.parent_path());
  WriteFileAtomic(out, csv.str());
  return out.string();
}

}  // namespace sparsenvs
