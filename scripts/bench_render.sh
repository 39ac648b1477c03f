#!/usr/bin/env bash
# Speed against error of the renderer on the two evaluation scenes (docs/benchmarks.md, "Speed against error").
# Each scene's configurations run in one process, side by side with its baseline (the weights'
# samples at full resolution, the sources encoded at the default feature scale, exact savings on);
# bench.csv holds the ratios.
#   bash scripts/bench_render.sh [data folder] [out folder]     (defaults ../shared/data, bench/)
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:-../shared/data}
out=${2:-bench}
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}  # another binary to compare: SPARSENVS=...
half="render_scale=0.5"
"$bin" bench --scene "$data/llff/fern" --views 1 --out "$out/fern" \
  --sweep render_scale=0.5,0.25 \
  --config "$half;skip_unseen=0" --config "$half;reuse_coarse=0" --config "$half;termination=1e-4" \
  --config "$half;coarse=24;fine=24" --config "$half;coarse=16;fine=16" \
  --config "$half;views=2" --config "$half;views=4" --config "$half;feature_scale=1" \
  --config "$half;threads=1" --config "$half;mirror=1"
"$bin" bench --scene "$data/blender/lego" --views 1 --out "$out/lego" \
  --sweep render_scale=0.5 \
  --config "$half;skip_unseen=0" --config "$half;empty_ray=1e-3" --config "$half;termination=1e-4" \
  --config "$half;empty_ray=1e-3;termination=1e-4" --config "$half;coarse=16;fine=16" \
  --config "$half;feature_scale=1"
