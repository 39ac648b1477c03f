#!/usr/bin/env bash
# The exact command that trains the shipped default weights (examples/weights/default/latest.ckpt).
# Run from the repository root; rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../.."
resume=()
[[ -f examples/weights/default/latest.ckpt ]] && resume=(--resume)
exec build/pipeline/cli/sparsenvs train \
  --data ../shared/data/train \
  --validation-scene beer \
  --out examples/weights/default \
  --steps 200000 \
  --batch-rays 512 \
  --lr 5e-4 --lr-end 5e-5 --lr-decay-steps 100000 \
  --min-views 2 --max-views 4 \
  --max-image-size 400 \
  --net.coarse_samples 32 --net.fine_samples 32 \
  --log-every 10 --checkpoint-every 100 --validate-every 500 \
  --seed 0 "${resume[@]}"
