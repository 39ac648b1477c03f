#!/usr/bin/env bash
# The shipped weights at step 20001 trained further with `--composite-background`: what a ray
# leaves transparent takes its scene's background colour, white in the Blender-format (generated
# object) scenes, instead of black. The shipped weights learned to put density on the white
# background, because black was the only thing an empty ray could render; lego's renders show that
# as white floaters in front of the object. Rendering the shipped weights over white without
# training for it lowered lego (docs/benchmarks.md). The branch recipe otherwise (branch_20001.sh:
# the default run's data and batch, 1e-4 to 5e-5 over 6000 steps, seed 1), on one process whose
# steps spread their rays over both threads.
# Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/background_20001
RANKS=1 exec bash examples/weights/experiments/branch_20001.sh $out examples/weights/default/latest.ckpt --composite-background
