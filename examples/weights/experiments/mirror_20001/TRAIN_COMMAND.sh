#!/usr/bin/env bash
# The shipped weights at step 20001 trained further with half the steps seeing their scene in a
# mirror (`--mirror 0.5`: the world reflected in x = 0, every image of the step flipped left to
# right): does more varied data move the plateau, where more capacity (grown_20001) did not?
#   The same network, data, draws and batch as the default run, and the same rate schedule as
#   grown_20001 (1e-4 to the floor 5e-5 over 6000 steps, seed 1), so that the two branches and
#   the default run's steps 14000-20001 (its rate fell from 1.0e-4 to 5e-5) compare.
# Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/mirror_20001
bash scripts/make_synth_data.sh 20 runs/synth
resume=()
[[ -f $out/latest.ckpt ]] && resume=(--resume)
exec bash scripts/train_distributed.sh 2 \
  --data ../shared/data/train \
  --scene runs/synth/synth_* \
  --validation-scene beer synth_forward_000 synth_object_000 \
  --init examples/weights/default/latest.ckpt \
  --out $out \
  --steps 200000 \
  --batch-rays 512 \
  --lr 1e-4 --lr-end 5e-5 --lr-decay-steps 6000 \
  --mirror 0.5 \
  --min-views 2 --max-views 4 \
  --max-image-size 400 \
  --log-every 10 --checkpoint-every 100 --validate-every 500 \
  --seed 1 "${resume[@]}"
