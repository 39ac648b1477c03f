#!/usr/bin/env bash
# Weights for fewer samples a pixel, both passes trained: surface_pass/TRAIN_COMMAND.sh trained only
# the 8 + 8 surface pass, and the coarse-to-fine pass that render's guide runs fell by 2.3 dB in
# its first 1618 steps. Here every step trains the coarse-to-fine pass as the default's last leg
# did and, beside it, the surface pass inside each ray's interval from that fine pass (`train
# --surface-joint`: one loss over coarse, fine and surface colours). The default's last leg
# (pixels400_schedule/TRAIN_COMMAND.sh: assembly_branch.sh over the 200 assemblies at 400x400, fresh
# Adam, the rate from 1e-4 to 5e-5 over 6000 steps, seed 1, one process), started from the default.
# Measured with `sparsenvs bench --config "surface=8;surface_context=8"` against the default weights
# at the same and at their default K 24 + C 16, validation scenes first. Rerunning it resumes where
# its checkpoint stopped; STEPS sets the step to stop at (6000 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
SYNTH_ARGS="--width 400 --height 400" STEPS=${STEPS:-6000} exec bash examples/weights/experiments/assembly_branch.sh 200 \
  runs/assembly200_400px examples/weights/experiments/surface_joint examples/weights/default/pixels400_schedule.ckpt \
  --surface-samples 8 --surface-context 8 --surface-margin 0.1 --surface-joint
