#!/usr/bin/env bash
# The default weights (assembly200 at step 6000) trained on with the rate annealed below the floor
# that every branch so far stopped at: from 5e-5 to 2.5e-5 over 3000 steps, Adam's moments carried
# over from the branch's checkpoint (--init-adam), the same data and shares as assembly_branch.sh
# (the 40 procedural scenes, the 200 assemblies, the real scenes at 0.23 of the steps), seed 2 so
# that the draws are new. The question: is the schedule's tail, not more data, what lego and the
# held-out objects are still short of? Rerunning it resumes where its checkpoint stopped; STEPS sets
# the step to stop at (3000 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
LR="5e-5 2.5e-5 3000" SEED=2 STEPS=${STEPS:-3000} exec bash examples/weights/experiments/assembly_branch.sh 200 \
  runs/assembly200 examples/weights/experiments/anneal200 examples/weights/experiments/assembly200/latest.ckpt --init-adam
