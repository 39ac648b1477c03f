#!/usr/bin/env bash
# Sets up, builds and runs sparsenvs on the shipped example (examples/fern3: three phone photos of
# LLFF's fern plus one held-out photo): sfm -> register -> normalize -> infer -> render -> eval with
# the shipped weights, then prints where the renders, metrics and report are.
#   bash scripts/demo.sh [workspace]        (default: ws/fern3)
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
bash scripts/setup.sh
bash scripts/configure.sh build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j "$(nproc)" --target sparsenvs
bin=build/pipeline/cli/sparsenvs
ws=${1:-ws/fern3}
"$bin" run --images examples/fern3/images --holdout examples/fern3/holdout/images --workspace "$ws" \
  --path-frames 24 --path-size 192
echo
echo "demo: done in $(( $(date +%s) - start )) s"
echo "  renders:  $ws/renders/views/ (stills, depth), $ws/renders/path.mp4 (camera path)"
echo "  metrics:  $ws/metrics/metrics.json, $ws/metrics/per_view.csv"
echo "  report:   $ws/metrics/report.html"
echo "  cameras:  $ws/scene/cameras.json, $ws/scene/poses_bounds.npy (reference: examples/fern3/poses_bounds.npy)"
