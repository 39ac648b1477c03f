#!/usr/bin/env bash
# The ray-position branch trained on beyond step 6005, where the default weights were taken from it
# (experiments/ray_position_averaged stays at that step: a test checks that the default is a copy
# of it). The first run copies that branch's checkpoint and log here and resumes them, so this run
# is the same as resuming ray_position_averaged in place would be: the branch recipe
# (branch_20001.sh), one process, the rate at its floor of 5e-5 from step 6000 on. Rerunning it
# resumes where its checkpoint stopped. STEPS sets the step to stop at (unbounded unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
from=examples/weights/experiments/ray_position_averaged
out=examples/weights/experiments/ray_position_long
# The log first, the checkpoint last and renamed into place: a first run cut short leaves no
# checkpoint to resume without its log, and the next run copies both again.
if [[ ! -f $out/latest.ckpt ]]; then
  cp "$from/train_log.csv" "$out/train_log.csv"
  cp "$from/latest.ckpt" "$out/latest.ckpt.tmp" && mv "$out/latest.ckpt.tmp" "$out/latest.ckpt"
fi
RANKS=1 exec bash examples/weights/experiments/branch_20001.sh $out runs/ray_position_init.ckpt
