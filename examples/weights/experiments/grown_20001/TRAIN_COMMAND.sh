#!/usr/bin/env bash
# A larger network grown from the shipped weights at step 20001 and trained further: does capacity
# move the plateau (beer validation 19.4-19.8 dB since step 7500, fern within 20.6-20.9)?
#   `sparsenvs grow`: density MLP 64 -> 128 wide, colour MLP 32 -> 64, view fusion 2 -> 3 layers
#   (33.5 instead of 19.0 MFLOP per ray); the grown network starts out computing exactly what the
#   step-20001 network computes.
#   Then the default run's data, draws and batch, with a short rate schedule from 1e-4 to the
#   floor 5e-5 over 6000 steps. Its control is the default run itself over its steps 14000-20001,
#   where its rate fell from 1.0e-4 to 5e-5.
# Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/grown_20001
mkdir -p runs
if [[ ! -f runs/grown_20001_init.ckpt ]]; then
  build/pipeline/cli/sparsenvs grow --checkpoint examples/weights/default/latest.ckpt --out runs/grown_20001_init.ckpt \
    --density-hidden 128 --color-hidden 64 --fusion-layers 3
fi
exec bash examples/weights/experiments/branch_20001.sh $out runs/grown_20001_init.ckpt
