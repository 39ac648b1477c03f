#!/usr/bin/env bash
# The default weights (assembly200 at step 6000) trained on over the same 200 assemblies written with
# 100 views each instead of 40 (`synth --views 100`: the same parts, light and first 40 cameras, 60
# cameras more), generated into runs/assembly200_views100. Sources are drawn from the 2·V nearest views
# of the target (V of 2-4): among 40 views on the hemisphere they lie 24 degrees from the target on
# average, against 11 for the Blender protocol's 3 nearest of lego's 100 training views (15 with 100
# views; a simulation of synth's camera draws and lego's transforms_train/test.json), and wider pools
# lowered beer's validation ("Wider source pools" in docs/experiments.md). The question: do sources as near as
# the protocol's move lego and the held-out objects? The rate stays at the floor the default ended at (5e-5), Adam's moments carried over
# (--init-adam), the same procedural scenes and shares as assembly_branch.sh, seed 3 for new draws.
# Rerunning it resumes where its checkpoint stopped; STEPS sets the step to stop at (2500 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
SYNTH_ARGS="--views 100" LR="5e-5 5e-5 2500" SEED=3 STEPS=${STEPS:-2500} exec bash examples/weights/experiments/assembly_branch.sh 200 \
  runs/assembly200_views100 examples/weights/experiments/views200 examples/weights/experiments/assembly200/latest.ckpt --init-adam
