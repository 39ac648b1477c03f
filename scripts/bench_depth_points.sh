#!/usr/bin/env bash
# The rendered depth against the points of many-photo reconstructions: `eval-llff --depth-points`
# on LLFF scene folders that hold their reconstruction as sparse/0 (`sparsenvs prepare` writes them,
# e.g. the validation photo collections of docs/training.md), under each protocol. Appends CSV rows
# (the header when the file is new):
#   scene,protocol,views,psnr,ssim,depth_points,depth_median_abs_rel,depth_within_10_percent
#   bash scripts/bench_depth_points.sh OUT.csv SCENE... [-- eval-llff options]
# PROTOCOLS (default "nearest3 sparse3") names the protocols; each run's metrics.json stays under
# OUT.csv's folder, eval/<protocol>_<scene>/.
set -euo pipefail
cd "$(dirname "$0")/.."
(($# >= 2)) || { sed -n '2,9p' "$0" >&2; exit 2; }
out=$1; shift
scenes=()
while (($#)) && [[ $1 != -- ]]; do scenes+=("$1"); shift; done
[[ ${1:-} == -- ]] && shift
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
dir=$(dirname "$out")/eval
mkdir -p "$dir"
[[ -s $out ]] || echo "scene,protocol,views,psnr,ssim,depth_points,depth_median_abs_rel,depth_within_10_percent" > "$out"
for scene in "${scenes[@]}"; do
  [[ -d $scene/sparse/0 ]] || { echo "bench_depth_points: $scene: no sparse/0 (a reconstruction to score the depth against)" >&2; exit 1; }
  name=$(basename "$scene")
  for protocol in ${PROTOCOLS:-nearest3 sparse3}; do
    "$bin" eval-llff --scene "$scene" --protocol "$protocol" --out "$dir/${protocol}_$name" "$@" > "$dir/${protocol}_$name.log"
    python3 - "$dir/${protocol}_$name/metrics.json" "$name" "$protocol" >> "$out" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
d = m["depth"]
print(f'{sys.argv[2]},{sys.argv[3]},{m["views"]},{m["psnr"]:.3f},{m["ssim"]:.4f},{d["points"]},{d["median_abs_rel"]:.4f},{d["within_10_percent"]:.4f}')
PY
    tail -n 1 "$out"
  done
done
