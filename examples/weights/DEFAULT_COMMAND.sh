#!/usr/bin/env bash
# The exact command behind examples/weights/default/ray_position.ckpt, the default weights of every
# command: the averaged weights (AVERAGE_COMMAND.sh) grown with a position code for the ray attention,
# trained 6005 steps by experiments/ray_position_averaged/TRAIN_COMMAND.sh (the branch recipe of
# experiments/branch_20001.sh, one process) and on to step 16000 by
# experiments/ray_position_long/TRAIN_COMMAND.sh (the same run continued from a copy), then copied as
# they are (3.5 MB with Adam's state, so that the branch can be trained on from them). It trains both
# to their steps, resuming where they stopped, and refuses if either has trained beyond its step.
# (The header of a copy made this way records the --steps of the last leg, as the shipped one does;
# on 2 cores the weights are the same, a step being deterministic for a given thread count, and a
# resumed run the same as one that never stopped.)
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
step_of() { "$bin" model-info --checkpoint "$1/latest.ckpt" | sed -n '1s/.*(step \([0-9]*\)).*/\1/p'; }
first=examples/weights/experiments/ray_position_averaged
long=examples/weights/experiments/ray_position_long
STEPS=6005 bash $first/TRAIN_COMMAND.sh
STEPS=16000 bash $long/TRAIN_COMMAND.sh
for branch_step in "$first 6005" "$long 16000"; do
  read -r branch want <<< "$branch_step"
  step=$(step_of "$branch")
  if [[ $step != "$want" ]]; then
    echo "DEFAULT_COMMAND.sh: $branch/latest.ckpt is at step $step, not $want" >&2
    exit 1
  fi
done
cp $long/latest.ckpt examples/weights/default/ray_position.ckpt
