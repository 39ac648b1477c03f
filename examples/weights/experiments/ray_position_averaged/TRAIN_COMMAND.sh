#!/usr/bin/env bash
# The averaged default weights grown with `--ray-position-frequencies 6` (the ray attention also reads
# each sample's position on its ray, as sin / cos of 2^k pi t for k < 6, through a map that starts at
# zero: the grown network computes what the default computes), trained on with the branch recipe
# (branch_20001.sh: the default run's data, draws and batch, 1e-4 to 5e-5 over 6000 steps, seed 1) on
# one process. Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
out=examples/weights/experiments/ray_position_averaged
init=runs/ray_position_init.ckpt
[[ -f $init ]] || "$bin" grow --checkpoint examples/weights/default/averaged.ckpt --ray-position-frequencies 6 --out "$init"
RANKS=1 exec bash examples/weights/experiments/branch_20001.sh $out "$init"
