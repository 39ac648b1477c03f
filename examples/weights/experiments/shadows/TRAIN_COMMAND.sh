#!/usr/bin/env bash
# The default weights (assembly200 at step 6000) trained on over the same 200 assemblies with cast
# shadows (`synth --shadows`: the same parts, paints, light, cameras and 200x200 images; a point the
# parts hide from the light keeps only the ambient term), generated into runs/assembly200_shadows.
# Lego's Blender renders have shadows and the assemblies had none. The question: does the network,
# having seen shadowed parts, render lego and the held-out objects better? The same rate, Adam and
# seed as views200 and pixels400 (5e-5 held, --init-adam, seed 3), so that the three compare.
# Rerunning it resumes where its checkpoint stopped; STEPS sets the step to stop at (2500 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
SYNTH_ARGS="--shadows" LR="5e-5 5e-5 2500" SEED=3 STEPS=${STEPS:-2500} exec bash examples/weights/experiments/assembly_branch.sh 200 \
  runs/assembly200_shadows examples/weights/experiments/shadows examples/weights/experiments/assembly200/latest.ckpt --init-adam
