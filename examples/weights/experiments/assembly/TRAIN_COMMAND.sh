#!/usr/bin/env bash
# The default weights before these (default/ray_position.ckpt) trained on with 60 procedural
# assemblies added (seeds 0-59, generated into runs/assembly): objects of 12-30 parts set against
# each other, nearly half of them thin (plates, rods, pins 0.03-0.1 across in a unit ball), a third
# cylinders, half of them glossy (Blinn-Phong). The question: do thin parts and highlights, which
# neither the procedural objects (a few fat spheres and boxes, matte) nor the real scenes hold much
# of, move the held-out object scenes? Its step 6000 was the default (default/assembly.ckpt,
# DEFAULT_COMMAND.sh) and is where assembly200 and pixels400_schedule start. Rerunning it resumes
# where its checkpoint stopped; STEPS sets the step to stop at (unbounded unless set); the recipe
# is assembly_branch.sh's.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
exec bash examples/weights/experiments/assembly_branch.sh 60 runs/assembly \
  examples/weights/experiments/assembly examples/weights/default/ray_position.ckpt
