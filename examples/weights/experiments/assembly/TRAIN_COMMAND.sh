#!/usr/bin/env bash
# The default weights (default/ray_position.ckpt) trained on with 60 procedural assemblies added
# (`synth --kind assembly`, seeds 0-59, generated here into runs/assembly; deterministic, about 4 s a
# scene): objects of 12-30 parts set against each other, nearly half of them thin (plates, rods,
# pins 0.03-0.1 across in a unit ball), a third cylinders, half of them glossy (Blinn-Phong). The
# question: do thin parts and highlights, which neither the procedural objects (a few fat spheres
# and boxes, matte) nor the real scenes hold much of, move the held-out object scenes? The branch
# recipe (branch_20001.sh, one process); --data-fraction 0.23 keeps the real scenes at their share
# of the default run's steps; synth_assembly_000 is held back for validation. Rerunning it resumes
# where its checkpoint stopped; STEPS sets the step to stop at (unbounded unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/assembly
more=runs/assembly
bash scripts/make_synth_data.sh 60 "$more" assembly
RANKS=1 EXTRA_SCENES="$more/synth_*" VALIDATION="beer synth_forward_000 synth_object_000 synth_assembly_000" \
  exec bash examples/weights/experiments/branch_20001.sh $out examples/weights/default/ray_position.ckpt --data-fraction 0.23
