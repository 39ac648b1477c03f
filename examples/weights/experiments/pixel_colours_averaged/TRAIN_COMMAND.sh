#!/usr/bin/env bash
# The averaged default weights grown with `--pixel-colours` (the view tokens and the colour head also
# read each source's pixel colour at the sample against the mean over the views, that mean and the spread,
# with zero weights to start: the grown network computes what the default computes), trained on
# with the branch recipe (branch_20001.sh: the default run's data, draws and batch, 1e-4 to 5e-5
# over 6000 steps, seed 1) on one process. Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
out=examples/weights/experiments/pixel_colours_averaged
init=runs/pixel_colours_init.ckpt
[[ -f $init ]] || "$bin" grow --checkpoint examples/weights/default/averaged.ckpt --pixel-colours --out "$init"
RANKS=1 exec bash examples/weights/experiments/branch_20001.sh $out "$init"
