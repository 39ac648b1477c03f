#!/usr/bin/env bash
# A branch of the shipped step-20001 weights with both the mirror and the wider pools of the two
# branches before it (--mirror 0.5, --pool-factor-max 4): another ingredient for the averaged
# default weights (docs/experiments.md, "Averaged weights"), trained on one process (RANKS=1).
# Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/mirrorpool_20001
RANKS=1 exec bash examples/weights/experiments/branch_20001.sh $out examples/weights/default/latest.ckpt --mirror 0.5 --pool-factor-max 4
