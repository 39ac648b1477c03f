#!/usr/bin/env bash
# A fresh rate cycle for the default weights, kept as snapshots to average: ray_position_long at
# step 16000 (the default) with its Adam moments, trained on at a constant rate of 1e-4 (twice the
# floor it stopped at) on the branch recipe's data, draws and batch (branch_20001.sh) with new
# batches (seed 2), keeping the weights every 1000 steps (step_<step>.ckpt) for `average`.
# Rerunning it resumes where its checkpoint stopped. STEPS sets the step to stop at (6000 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
RANKS=1 LR="1e-4 1e-4 6000" SEED=2 STEPS=${STEPS:-6000} exec bash examples/weights/experiments/branch_20001.sh \
  examples/weights/experiments/ray_position_swa examples/weights/experiments/ray_position_long/latest.ckpt --init-adam \
  --keep-every 1000
