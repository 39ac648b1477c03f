#!/usr/bin/env bash
# The furniture branch: the shipped run's command from its step-4023 checkpoint, plus the furniture
# scenes (lazy images), the real scenes' share of the draw kept at the baseline's 11/51.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
steps=${1:?steps}
exec bash scripts/train_distributed.sh 2 \
  --data ../shared/data/train \
  --scene runs/synth/synth_* runs/furniture/object_* runs/furniture/forward_* \
  --validation-scene beer synth_forward_000 synth_object_000 \
  --out runs/branch_furniture \
  --steps "$steps" \
  --batch-rays 512 \
  --lr 5e-4 --lr-end 5e-5 --lr-decay-steps 100000 \
  --min-views 2 --max-views 4 \
  --max-image-size 400 \
  --net.coarse_samples 32 --net.fine_samples 32 \
  --log-every 10 --checkpoint-every 100 --validate-every 500 \
  --data-fraction 0.2157 --lazy-images \
  --seed 0 --resume
