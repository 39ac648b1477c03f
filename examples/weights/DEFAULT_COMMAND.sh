#!/usr/bin/env bash
# The exact command behind examples/weights/default/ray_position.ckpt, the default weights of every
# command: the averaged weights (AVERAGE_COMMAND.sh) grown with a position code for the ray attention
# and trained on 6005 steps by experiments/ray_position_averaged/TRAIN_COMMAND.sh (the branch recipe
# of experiments/branch_20001.sh, one process), then copied as they are (3.5 MB with Adam's state,
# so that the branch can be trained on from them). It trains the branch to step 6005, resuming it if
# it stopped before, and refuses if the branch has trained beyond that step. (The copy's header then
# records --steps 6005 where the shipped one records the branch's 200000; on 2 cores the weights are
# the same, a step being deterministic for a given thread count.)
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
branch=examples/weights/experiments/ray_position_averaged
STEPS=6005 bash $branch/TRAIN_COMMAND.sh
step=$("$bin" model-info --checkpoint $branch/latest.ckpt | sed -n '1s/.*(step \([0-9]*\)).*/\1/p')
if [[ $step != 6005 ]]; then
  echo "DEFAULT_COMMAND.sh: $branch/latest.ckpt is at step $step, not 6005" >&2
  exit 1
fi
cp $branch/latest.ckpt examples/weights/default/ray_position.ckpt
