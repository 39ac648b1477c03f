#!/usr/bin/env bash
# Renders the furniture training scenes from Debian's Sweet Home 3D catalogues (installed by
# `bash scripts/setup.sh --training`): one object-centric scene per model (50 views, 400 x 400,
# Blender format) and forward-facing scenes of several models on a floor before a wall (30 views,
# 400 x 300, LLFF format). Deterministic; a rerun skips the scenes already written.
#   bash scripts/make_furniture_data.sh [object scenes = 820] [forward scenes = 200] [out = runs/furniture]
set -euo pipefail
cd "$(dirname "$0")/.."
objects=${1:-820}
forward=${2:-200}
out=${3:-runs/furniture}
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
"$bin" synth --source furniture --kind object --count "$objects" --seed 0 --out "$out"
"$bin" synth --source furniture --kind forward --count "$forward" --seed 0 --out "$out"
echo "furniture: $(ls -d "$out"/object_* "$out"/forward_* 2>/dev/null | wc -l) scenes, $(du -sh "$out" | cut -f1) in $out"
