#!/usr/bin/env bash
# Do training steps whose sources are spread like a user's photos make weights better at the
# sparse-input protocol (eval-llff --protocol sparse3: the same 3 sources for every view)? The branch
# recipe (experiments/branch_20001.sh: fresh Adam, the rate from 1e-4 towards 5e-5 over 6000 steps,
# seed 1, one process) from the default (default/pixels400_schedule.ckpt), on the real scenes of
# ../shared/data/train (half the steps) and the 40 procedural scenes with the first 40 of the
# default's assemblies at 400x400 (the other half), with --spread 0.5: half the steps take their 2-3
# sources spread over the whole capture (SpreadSources) instead of among the target's nearest.
# Validation: beer and the seed-0 procedural scenes, held out of the batches. STEPS sets the step to
# stop at (6000 unless set); rerunning resumes where the checkpoint stopped. Snapshots every 2000
# steps (step_*.ckpt, not committed) for the evaluation along the way.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
bash scripts/make_synth_data.sh 40 runs/assembly200_400px assembly 0 --width 400 --height 400
RANKS=1 STEPS=${STEPS:-6000} EXTRA_SCENES="runs/assembly200_400px/synth_assembly_0[0-3]?" \
  VALIDATION="beer synth_forward_000 synth_object_000 synth_assembly_000" \
  exec bash examples/weights/experiments/branch_20001.sh examples/weights/experiments/spread \
  examples/weights/default/pixels400_schedule.ckpt --data-fraction 0.5 --spread 0.5 --keep-every 2000
