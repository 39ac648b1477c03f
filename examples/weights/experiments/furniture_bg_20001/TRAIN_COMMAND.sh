#!/usr/bin/env bash
# The shipped weights at step 20001 trained further with `--composite-background` and 100 of the
# furniture object scenes (scripts/make_furniture_data.sh's first 100: Sweet Home 3D models,
# 50 views each at 400 x 400 on the upper hemisphere or the whole sphere, white under their alpha).
# The furniture comparison (furniture_4023_5491) had trained with all 1019 furniture scenes drawn
# like any other, so about 95 % of its steps, and with black under every transparent pixel: its
# weights had to put density on the white background of every object scene. Here a quarter of the
# steps draw one of the 12 real scenes (`--data-fraction 0.25`, about their share in the default
# run), the rest one of the 38 procedural or 100 furniture scenes. Otherwise the branch recipe
# (branch_20001.sh: 1e-4 to 5e-5 over 6000 steps, seed 1, the default run's batch), on one process
# whose steps spread their rays over both threads.
# Needs the furniture catalogues (`bash scripts/setup.sh --training`). Rerunning it resumes the run
# where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/furniture_bg_20001
"${SPARSENVS:-build/pipeline/cli/sparsenvs}" synth --source furniture --kind object --count 100 --seed 0 --out runs/furniture
EXTRA_SCENES="runs/furniture/object_*" RANKS=1 exec bash examples/weights/experiments/branch_20001.sh $out \
  examples/weights/default/latest.ckpt --composite-background --data-fraction 0.25
