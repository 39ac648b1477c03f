#!/usr/bin/env bash
# A branch of the averaged default weights whose every step draws its sample counts: coarse k from
# 16..64, fine the same (the network's 32 + 32 ratio), so that the weights learn to render with
# counts other than their own (docs/experiments.md, "Sample counts"). Otherwise v3mirror_averaged's recipe:
# exactly 3 sources, half the steps mirrored, the branch recipe's rate (branch_20001.sh), seed 2,
# one process. Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/samples_averaged
RANKS=1 VIEWS="3 3" SEED=2 exec bash examples/weights/experiments/branch_20001.sh $out examples/weights/default/averaged.ckpt \
  --mirror 0.5 --min-samples 16 --max-samples 64
