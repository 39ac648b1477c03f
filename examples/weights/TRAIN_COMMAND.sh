#!/usr/bin/env bash
# The exact command that trained the first run of the default's lineage (its step-20001 weights,
# examples/weights/default/latest.ckpt until they left the tree: docs/training.md says how to get
# them back from git). Run from anywhere; rerunning it resumes the run where that checkpoint
# stopped (without it, it trains afresh).
#   steps 0-452:  the 12 real training scenes only (beer held back for validation)
#   steps 452-:   plus 40 procedural scenes from scripts/make_synth_data.sh (synth_forward_000 and
#                 synth_object_000 held back for validation)
#   steps 3176-:  the same global batches over 2 data-parallel ranks of one thread each
#                 (scripts/train_distributed.sh; measured 1.4-1.8x the steps per second of one process)
#   steps 4023-5491 are also the baseline of the furniture comparison: the same command from step
#                 4023 with the furniture scenes added (examples/weights/experiments/furniture_4023_5491/)
#                 scored lower on fern and lego, so this run goes on without them
#   steps 7184-:  --lr-decay-steps 100000 -> 20000 (the rate drops from 4.2e-4 to 2.2e-4 and reaches
#                 5e-5 at step 20000): the mean batch PSNR had been flat at 19.7-20.1 dB for 2.5k steps,
#                 and at about 1 s per step the 100k-step decay would not reach its low rates in the
#                 steps this project can run on 2 cores
set -euo pipefail
cd "$(dirname "$0")/../.."
bash scripts/make_synth_data.sh 20 runs/synth
resume=()
[[ -f examples/weights/default/latest.ckpt ]] && resume=(--resume)
exec bash scripts/train_distributed.sh 2 \
  --data ../shared/data/train \
  --scene runs/synth/synth_* \
  --validation-scene beer synth_forward_000 synth_object_000 \
  --out examples/weights/default \
  --steps 200000 \
  --batch-rays 512 \
  --lr 5e-4 --lr-end 5e-5 --lr-decay-steps 20000 \
  --min-views 2 --max-views 4 \
  --max-image-size 400 \
  --net.coarse_samples 32 --net.fine_samples 32 \
  --log-every 10 --checkpoint-every 100 --validate-every 500 \
  --seed 0 "${resume[@]}"
