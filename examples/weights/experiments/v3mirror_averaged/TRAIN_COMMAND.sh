#!/usr/bin/env bash
# A branch of the averaged default weights (not of step 20001, as the branches beside it are):
# every step with exactly 3 sources, the number every protocol renders with (the default run
# draws 2-4), and half the steps mirrored (--mirror 0.5, the best single branch on lego). The
# branch recipe otherwise (branch_20001.sh: 1e-4 decaying to 5e-5 over 6k steps), seed 2, one
# process (docs/experiments.md, "Averaged weights"). Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/v3mirror_averaged
RANKS=1 VIEWS="3 3" SEED=2 exec bash examples/weights/experiments/branch_20001.sh $out examples/weights/default/averaged.ckpt --mirror 0.5
