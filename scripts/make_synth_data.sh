#!/usr/bin/env bash
# Generates procedural training scenes (deterministic; skips scenes already written). Each scene is
# written to DIR.tmp and renamed to DIR when complete, so a run killed midway leaves no scene that
# looks finished and is not; rerunning completes it.
#   bash scripts/make_synth_data.sh [count per kind = 20] [out = runs/synth] [kinds = "forward object"]
set -euo pipefail
cd "$(dirname "$0")/.."
count=${1:-20}
out=${2:-runs/synth}
kinds=${3:-forward object}
bin=build/pipeline/cli/sparsenvs
for kind in $kinds; do
  for ((i = 0; i < count; i++)); do
    dir=$(printf "%s/synth_%s_%03d" "$out" "$kind" "$i")
    [[ -e "$dir/poses_bounds.npy" || -e "$dir/transforms_train.json" ]] && continue
    rm -rf "$dir.tmp"
    "$bin" synth --seed "$i" --kind "$kind" --out "$dir.tmp" >/dev/null
    mv "$dir.tmp" "$dir"
  done
done
echo "synth: $(ls -d "$out"/synth_* | wc -l) scenes in $out"
