#!/usr/bin/env bash
# Generates procedural training scenes (deterministic; skips scenes already written). Each scene is
# written to DIR.tmp and renamed to DIR when complete, so a run killed midway leaves no scene that
# looks finished and is not; rerunning completes it.
#   bash scripts/make_synth_data.sh [end = 20] [out = runs/synth] [kinds = "forward object"] [first = 0] [synth arguments]
# writes seeds first .. end-1 of each kind (the first 20 of each by default); further arguments go to
# every `synth` (e.g. --views 100). A scene already written is kept whatever arguments made it, so
# scenes made with other arguments belong in another folder.
set -euo pipefail
cd "$(dirname "$0")/.."
end=${1:-20}
out=${2:-runs/synth}
kinds=${3:-forward object}
first=${4:-0}
shift $(($# < 4 ? $# : 4))
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
for kind in $kinds; do
  for ((i = first; i < end; i++)); do
    dir=$(printf "%s/synth_%s_%03d" "$out" "$kind" "$i")
    [[ -e "$dir/poses_bounds.npy" || -e "$dir/transforms_train.json" ]] && continue
    rm -rf "$dir.tmp"
    "$bin" synth --seed "$i" --kind "$kind" "$@" --out "$dir.tmp" >/dev/null
    mv "$dir.tmp" "$dir"
  done
done
echo "synth: $(ls -d "$out"/synth_* | wc -l) scenes in $out"
