#!/usr/bin/env bash
# The shipped weights at step 20001 trained further with half the steps seeing their scene in a
# mirror (`--mirror 0.5`: the world reflected in x = 0, every image of the step flipped left to
# right): does more varied data move the plateau, where more capacity (grown_20001) did not?
#   The same network, data, draws and batch as the default run, and the same rate schedule as
#   grown_20001 (1e-4 to the floor 5e-5 over 6000 steps, seed 1), so that the two branches and
#   the default run's steps 14000-20001 (its rate fell from 1.0e-4 to 5e-5) compare.
# Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/mirror_20001
exec bash examples/weights/experiments/branch_20001.sh $out examples/weights/default/latest.ckpt --mirror 0.5
