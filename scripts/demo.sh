#!/usr/bin/env bash
# Sets up, builds and runs sparsenvs on the shipped example (examples/fern3: three phone photos).
# Until the rendering stages land, the demo estimates the photos' poses and intrinsics (sfm),
# converts them to LLFF conventions (normalize), compares them with the LLFF release's poses of the
# same photos, and exports the cameras for COLMAP, LLFF loaders and instant-ngp / nerfstudio.
#   bash scripts/demo.sh [workspace]        (default: ws/fern3)
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
bash scripts/setup.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j "$(nproc)" --target sparsenvs
bin=build/pipeline/cli/sparsenvs
ws=${1:-ws/fern3}
"$bin" sfm --images examples/fern3/images --workspace "$ws" --force
"$bin" normalize --workspace "$ws"
for format in colmap-txt colmap-bin llff transforms; do
  "$bin" export --workspace "$ws" --format "$format"
done
QT_QPA_PLATFORM=offscreen colmap model_analyzer --path "$ws/colmap/sparse/0" 2>&1 | grep -E "Registered images|Points|reprojection" || true
echo
echo "demo: done in $(( $(date +%s) - start )) s"
echo "  workspace:        $ws (manifest.json; colmap/logs/*.log)"
echo "  cameras:          $ws/scene/cameras.json, $ws/scene/poses_bounds.npy (reference: examples/fern3/poses_bounds.npy)"
echo "  COLMAP model:     $ws/colmap/sparse/0  (colmap gui: File > Import model, images in $ws/images)"
echo "  instant-ngp:      $ws/export/transforms/transforms.json"
