#!/usr/bin/env bash
# The shipped weights at step 20001 trained further with sources drawn from wider pools
# (`--pool-factor-max 4`: each step's V sources come from the k·V nearest views, k drawn from
# 2, 3, 4, where the default run always used 2·V). The training scenes are dense captures, so the
# 2·V nearest views sit 2-3° apart (median parallax) in the forward-facing ones, while three
# photos a user takes, like fern's raw IMG_4026 / 4030 / 4034, sit about 6° apart.
#   Everything else is the recipe of the other step-20001 branches (branch_20001.sh).
# Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/pool_20001
exec bash examples/weights/experiments/branch_20001.sh $out examples/weights/default/latest.ckpt --pool-factor-max 4
