#!/usr/bin/env bash
# The exact command behind examples/weights/default/pixels400_schedule.ckpt, the default weights of
# every command, and behind the two defaults it was trained from,
# examples/weights/default/ray_position.ckpt and examples/weights/default/assembly.ckpt, each the
# start of the leg after it. The averaged weights
# (AVERAGE_COMMAND.sh) grown with a position code for the ray attention, trained 6005 steps by
# experiments/ray_position_averaged/TRAIN_COMMAND.sh (the branch recipe of
# experiments/branch_20001.sh, one process) and on to step 16000 by
# experiments/ray_position_long/TRAIN_COMMAND.sh (the same run continued from a copy), copied to
# ray_position.ckpt; then trained 6000 steps from that copy, with procedural assemblies among the
# scenes, by experiments/assembly/TRAIN_COMMAND.sh (the branch recipe again, fresh Adam) and copied
# to assembly.ckpt; then 6000 steps from that copy with 200 assemblies rendered at 400x400 (the
# same seeds as assembly200's) by experiments/pixels400_schedule/TRAIN_COMMAND.sh and copied to
# pixels400_schedule.ckpt. The default before it, experiments/assembly200/latest.ckpt, is the same
# 6000 steps from assembly.ckpt over the assemblies at 200x200 (its own TRAIN_COMMAND.sh); it is not
# a leg of this one. The copies are the checkpoints as they are (3.5 MB with Adam's state, so that a
# branch can be trained on from them).
# The legs' own checkpoints left the tree, and so did the copies but the last (docs/training.md
# says how to get them back from git); without them each leg trains again from the copy before it. It trains each leg to its step,
# resuming where it stopped, and refuses if one has trained beyond
# its step. (The header of a copy made this way records the --steps of the leg's last run, as the
# shipped ones do; on 2 cores the weights are the same, a step being deterministic for a given
# thread count, and a resumed run the same as one that never stopped.)
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
step_of() { "$bin" model-info --checkpoint "$1/latest.ckpt" | sed -n '1s/.*(step \([0-9]*\)[^0-9].*/\1/p'; }
# Trains a branch to its step (resuming; nothing to do when it is there), refuses one beyond it, and
# copies its checkpoint to examples/weights/default/COPY when a third argument names one.
leg() {
  STEPS=$2 bash "$1/TRAIN_COMMAND.sh"
  local step
  step=$(step_of "$1")
  if [[ $step != "$2" ]]; then
    echo "DEFAULT_COMMAND.sh: $1/latest.ckpt is at step $step, not $2" >&2
    exit 1
  fi
  if [[ $# -ge 3 ]]; then cp "$1/latest.ckpt" "examples/weights/default/$3"; fi
}
leg examples/weights/experiments/ray_position_averaged 6005
leg examples/weights/experiments/ray_position_long 16000 ray_position.ckpt
leg examples/weights/experiments/assembly 6000 assembly.ckpt
leg examples/weights/experiments/pixels400_schedule 6000 pixels400_schedule.ckpt
