#!/usr/bin/env bash
# The default weights (default/assembly.ckpt: 6000 steps with 60 procedural assemblies among the
# scenes) trained on with 200 of them (seeds 0-199, generated here into runs/assembly200; the first
# 60 are the ones the default saw). The question: do more assemblies move the held-out object
# scenes and lego further, where the first 60 moved them by 0.42 and 0.22 dB? The branch recipe
# again (branch_20001.sh, one process, fresh Adam, the rate from 1e-4 to 5e-5 over 6000 steps),
# --data-fraction 0.23 as before, synth_assembly_000 held back for validation. Rerunning it resumes
# where its checkpoint stopped; STEPS sets the step to stop at (unbounded unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/assembly200
more=runs/assembly200
bash scripts/make_synth_data.sh 200 "$more" assembly
RANKS=1 EXTRA_SCENES="$more/synth_*" VALIDATION="beer synth_forward_000 synth_object_000 synth_assembly_000" \
  exec bash examples/weights/experiments/branch_20001.sh $out examples/weights/default/assembly.ckpt --data-fraction 0.23
