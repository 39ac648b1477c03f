#!/usr/bin/env bash
# The fused CPU kernels against LibTorch's operations (docs/benchmarks.md, "Fused kernels"), on the
# protocol's views: fern's 3 and lego's 25, each scene in one process. The baseline is the weights'
# own samples with the kernels (bench's default); `fused=0` is the same render in LibTorch's
# operations, the render of before the kernels. bench.csv holds PSNR, SSIM, seconds, samples per ray
# and the matmul rate measured before each configuration.
#   bash scripts/bench_kernels.sh [data folder] [out folder]     (defaults ../shared/data, runs/bench/)
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:-../shared/data}
out=${2:-runs/bench}
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
k24="surface=24;surface_context=16"
k16="surface=16;surface_context=16"
"$bin" bench --scene "$data/llff/fern" --views 3 --out "$out/kernels_fern" \
  --config "fused=0" --config "$k24;fused=0" --config "$k24" --config "$k16" \
  --config "views=2" --config "views=4" --config "views=6"
"$bin" bench --scene "$data/blender/lego" --views 25 --out "$out/kernels_lego" \
  --config "fused=0" --config "$k24;fused=0" --config "$k24" --config "$k16"
