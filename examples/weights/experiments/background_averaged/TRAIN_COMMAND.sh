#!/usr/bin/env bash
# The averaged default weights (examples/weights/default/averaged.ckpt) trained further with
# `--composite-background` (what a ray leaves transparent takes the scene's background: white for
# the generated object scenes and the Blender-format training scenes) and half the steps mirrored,
# seed 2 so that its draws differ from every earlier branch's. Otherwise the branch recipe
# (branch_20001.sh: 1e-4 to 5e-5 over 6000 steps, the default run's data and batch) on one process
# whose steps spread their rays over both threads. Rerunning it resumes where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/background_averaged
SEED=2 RANKS=1 exec bash examples/weights/experiments/branch_20001.sh $out \
  examples/weights/default/averaged.ckpt --composite-background --mirror 0.5
