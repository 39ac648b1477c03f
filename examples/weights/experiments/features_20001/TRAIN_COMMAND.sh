#!/usr/bin/env bash
# The shipped weights at step 20001 with a feature-net encoder twice as wide, trained further: is the
# plateau the features' (260k of the 300k parameters), where wider per-ray heads (grown_20001) and
# mirrored scenes (mirror_20001) left fern where it was?
#   `sparsenvs grow`: encoder 16 / 32 / 48 -> 32 / 64 / 96 channels at H/2, H/4, H/8 (the H/16 width,
#   the feature Transformer's, and the 32 output channels stay); 605k instead of 260k feature-net
#   parameters, 2.9x its FLOPs per image, the per-ray network unchanged. The grown network starts out
#   computing exactly what the step-20001 network computes.
#   Then grown_20001's data, draws, batch and rate schedule (1e-4 to the floor 5e-5 over 6000 steps,
#   seed 1), so that the three branches and the default run's steps 14000-20001 compare.
# Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/features_20001
mkdir -p runs
if [[ ! -f runs/features_20001_init.ckpt ]]; then
  build/pipeline/cli/sparsenvs grow --checkpoint examples/weights/default/latest.ckpt --out runs/features_20001_init.ckpt \
    --enc-channels-1 32 --enc-channels-2 64 --enc-channels-3 96
fi
exec bash examples/weights/experiments/branch_20001.sh $out runs/features_20001_init.ckpt
