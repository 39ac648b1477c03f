#!/usr/bin/env bash
# A fresh rate cycle for the default weights, kept as snapshots to average: ray_position_long at
# step 16000 (the default) with its Adam moments, trained on at a constant rate of 1e-4 (twice the
# floor it stopped at) on the branch recipe's data, draws and batch (branch_20001.sh) with new
# batches (seed 2), keeping the weights every 1000 steps (step_<step>.ckpt) for `average`.
# Rerunning it resumes where its checkpoint stopped. STEPS sets the step to stop at (6000 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/ray_position_swa
bash scripts/make_synth_data.sh 20 runs/synth
resume=()
[[ -f $out/latest.ckpt ]] && resume=(--resume)
exec bash scripts/train_distributed.sh 1 \
  --data ../shared/data/train \
  --scene runs/synth/synth_* \
  --validation-scene beer synth_forward_000 synth_object_000 \
  --init examples/weights/experiments/ray_position_long/latest.ckpt --init-adam \
  --out "$out" \
  --steps "${STEPS:-6000}" \
  --batch-rays 512 \
  --lr 1e-4 --lr-end 1e-4 --lr-decay-steps 6000 \
  --min-views 2 --max-views 4 \
  --max-image-size 400 \
  --log-every 10 --checkpoint-every 100 --keep-every 1000 --validate-every 500 \
  --seed 2 "${resume[@]}"
