#!/usr/bin/env bash
# The default weights (assembly200 at step 6000) trained on over the same 200 assemblies rendered at
# 400x400 instead of 200x200 (`synth --width 400 --height 400`: the same parts, light, cameras and
# field of view, twice the pixels across), generated into runs/assembly200_400px. The trainer keeps
# images up to 400 px (--max-image-size), so the real scenes were seen at up to 400 px and the object
# scenes at 200, where the Blender protocol renders lego at 400x400 from sources of that size. The
# question: do the assemblies at the protocol's resolution move lego and the held-out objects? The
# same rate, Adam and seed as views200 (5e-5 held, --init-adam, seed 3), so that the two compare.
# Rerunning it resumes where its checkpoint stopped; STEPS sets the step to stop at (4500 unless set:
# the first run stopped at 2500, a second session trained it on to 4500).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
SYNTH_ARGS="--width 400 --height 400" LR="5e-5 5e-5 2500" SEED=3 STEPS=${STEPS:-4500} exec bash examples/weights/experiments/assembly_branch.sh 200 \
  runs/assembly200_400px examples/weights/experiments/pixels400 examples/weights/experiments/assembly200/latest.ckpt --init-adam
