#!/usr/bin/env bash
# A branch of the averaged default weights (not of step 20001, as the branches beside it are):
# every step with exactly 3 sources, the number every protocol renders with (the default run
# draws 2-4), and half the steps mirrored (--mirror 0.5, the best single branch on lego). The
# branch recipe otherwise: 1e-4 decaying to 5e-5 over 6k steps, one process (README, "Averaged
# weights"). Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/v3mirror_averaged
bash scripts/make_synth_data.sh 20 runs/synth
resume=()
[[ -f $out/latest.ckpt ]] && resume=(--resume)
exec bash scripts/train_distributed.sh 1 \
  --data ../shared/data/train \
  --scene runs/synth/synth_* \
  --validation-scene beer synth_forward_000 synth_object_000 \
  --init examples/weights/default/averaged.ckpt \
  --out "$out" \
  --steps 200000 \
  --batch-rays 512 \
  --lr 1e-4 --lr-end 5e-5 --lr-decay-steps 6000 \
  --min-views 3 --max-views 3 \
  --mirror 0.5 \
  --max-image-size 400 \
  --log-every 10 --checkpoint-every 100 --validate-every 500 \
  --seed 2 "${resume[@]}"
