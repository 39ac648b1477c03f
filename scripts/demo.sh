#!/usr/bin/env bash
# Sets up, builds and runs sparsenvs on the shipped example (examples/fern3).
# Until the photos-to-views stages land, the demo imports the example with its reference cameras and
# exports them for COLMAP, LLFF loaders and instant-ngp / nerfstudio.
#   bash scripts/demo.sh [workspace]        (default: ws/fern3)
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
bash scripts/setup.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j "$(nproc)" --target sparsenvs
bin=build/pipeline/cli/sparsenvs
ws=${1:-ws/fern3}
"$bin" import-llff --scene examples/fern3 --workspace "$ws" --factor 1
for format in colmap-txt colmap-bin llff transforms; do
  "$bin" export --workspace "$ws" --format "$format"
done
QT_QPA_PLATFORM=offscreen colmap model_analyzer --path "$ws/export/colmap-txt" 2>&1 | grep -E "Cameras|Registered images" || true
echo
echo "demo: done in $(( $(date +%s) - start )) s"
echo "  workspace:        $ws (manifest.json, scene/cameras.json, scene/poses_bounds.npy)"
echo "  COLMAP model:     $ws/export/colmap-txt  (colmap gui: File > Import model, images in $ws/images)"
echo "  LLFF:             $ws/export/llff/poses_bounds.npy"
echo "  instant-ngp:      $ws/export/transforms/transforms.json"
