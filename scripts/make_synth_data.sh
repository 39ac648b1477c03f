#!/usr/bin/env bash
# Generates the procedural training scenes (deterministic; skips scenes already written).
#   bash scripts/make_synth_data.sh [count per kind = 20] [out = runs/synth]
set -euo pipefail
cd "$(dirname "$0")/.."
count=${1:-20}
out=${2:-runs/synth}
bin=build/pipeline/cli/sparsenvs
for kind in forward object; do
  for ((i = 0; i < count; i++)); do
    dir=$(printf "%s/synth_%s_%03d" "$out" "$kind" "$i")
    [[ -e "$dir/poses_bounds.npy" || -e "$dir/transforms_train.json" ]] && continue
    "$bin" synth --seed "$i" --kind "$kind" --out "$dir" >/dev/null
  done
done
echo "synth: $(ls -d "$out"/synth_* | wc -l) scenes in $out"
