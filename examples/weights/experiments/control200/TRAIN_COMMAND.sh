#!/usr/bin/env bash
# The control for views200, pixels400 and shadows: the default weights (assembly200 at step 6000)
# trained on with their recipe (5e-5 held, --init-adam, seed 3, the same procedural scenes and
# shares) over the 200 assemblies the default itself saw, unchanged, in runs/assembly200. All three
# branches put lego's first five views 0.08-0.15 dB below the default and the held-out objects
# 0.15-1.09 above it. The question: does that pattern come from the recipe (2500 more steps at a held
# 5e-5) rather than from what each branch changed in the assemblies? Rerunning it resumes where its
# checkpoint stopped; STEPS sets the step to stop at (2500 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
LR="5e-5 5e-5 2500" SEED=3 STEPS=${STEPS:-2500} exec bash examples/weights/experiments/assembly_branch.sh 200 \
  runs/assembly200 examples/weights/experiments/control200 examples/weights/experiments/assembly200/latest.ckpt --init-adam
