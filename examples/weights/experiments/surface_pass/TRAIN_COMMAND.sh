#!/usr/bin/env bash
# Weights for fewer samples a pixel: can the network learn to render from 8 samples inside the
# surface interval and 8 over the whole ray (what `render --surface-samples 8 --surface-context 8`
# evaluates a pixel with, 16 where the default needs 24 + 16 to stay within 0.1 dB of its own 64)?
# The default's last leg (pixels400_schedule/TRAIN_COMMAND.sh: assembly_branch.sh over the 200
# assemblies at 400x400, fresh Adam, the rate from 1e-4 to 5e-5 over 6000 steps, seed 1, one
# process), started from the default itself (default/pixels400_schedule.ckpt), every step training
# the surface pass (`train --surface-samples 8 --surface-context 8`: each ray's interval from its own
# render with the weights' 32 + 32 samples, no gradient, widened by render's margin 0.1). Measured
# with `sparsenvs bench --config "surface=8;surface_context=8"` against the default weights at the
# same and at their default K 24 + C 16, on the validation scenes first. Rerunning it resumes where
# its checkpoint stopped; STEPS sets the step to stop at (6000 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
SYNTH_ARGS="--width 400 --height 400" STEPS=${STEPS:-6000} exec bash examples/weights/experiments/assembly_branch.sh 200 \
  runs/assembly200_400px examples/weights/experiments/surface_pass examples/weights/default/pixels400_schedule.ckpt \
  --surface-samples 8 --surface-context 8 --surface-margin 0.1
