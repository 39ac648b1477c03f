#!/usr/bin/env bash
# The shipped weights at step 20001 trained further with their sources encoded at twice their size
# (`--feature-scale 2`: the feature net sees each source enlarged, its maps at H/2 of the image
# instead of H/4). Rendering with the shipped weights at that scale, which they were not trained
# at, raised fern by 0.51 dB and lego's first five test views by 0.31 dB (docs/experiments.md, "Finer feature
# maps at render time"); this run asks whether weights that learn at that scale gain more. Its
# validation renders at that scale too.
#   Everything else is the recipe of the other step-20001 branches (branch_20001.sh).
# Rerunning it resumes the run where its checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/fscale2_20001
exec bash examples/weights/experiments/branch_20001.sh $out examples/weights/default/latest.ckpt --feature-scale 2
