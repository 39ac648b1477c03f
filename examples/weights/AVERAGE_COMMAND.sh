#!/usr/bin/env bash
# The exact command behind examples/weights/default/averaged.ckpt: the mean of the weights of the
# shipped run at step 20001 (examples/weights/default/latest.ckpt, TRAIN_COMMAND.sh) and of the
# five branches trained on from it with the same network (examples/weights/experiments/*, each with
# its TRAIN_COMMAND.sh and training log). The branches that grew the network cannot be averaged with
# it (grown_20001, features_20001). Two of the five were trained with --composite-background; the
# mean renders as the first checkpoint does, what a ray leaves transparent black.
# The branches' checkpoints left the tree when their experiments ended, and its input and output
# under examples/weights/default/ later; docs/training.md and docs/experiments.md say how to get
# them back from git (or rerun each branch's TRAIN_COMMAND.sh).
set -euo pipefail
cd "$(dirname "$0")/../.."
e=examples/weights/experiments
exec "${SPARSENVS:-build/pipeline/cli/sparsenvs}" average \
  --checkpoint examples/weights/default/latest.ckpt \
    $e/mirror_20001/latest.ckpt $e/pool_20001/latest.ckpt $e/fscale2_20001/latest.ckpt \
    $e/background_20001/latest.ckpt $e/furniture_bg_20001/latest.ckpt \
  --out examples/weights/default/averaged.ckpt
