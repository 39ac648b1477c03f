#!/usr/bin/env bash
# The default weights (default/ray_position.ckpt) trained on with ten times the procedural scenes:
# the branch recipe (branch_20001.sh, one process) over its 40 scenes (seeds 0-19 of each kind)
# plus seeds 20-199 of each kind, generated here into runs/synth200 (deterministic; about 1.5 s a
# scene). The question: does more generated data move the held-out scenes, lego above all, where
# more steps on the same data did not? --data-fraction 0.23 keeps the real scenes at the share of
# the steps they had in the default run (12 of its 52 scenes), so that only the generated ones grow;
# without it each of the 412 scenes would be drawn alike and the real ones would get 3% of the steps.
# Rerunning it resumes where its checkpoint stopped; STEPS sets the step to stop at (unbounded
# unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
out=examples/weights/experiments/synth200
more=runs/synth200
bash scripts/make_synth_data.sh 200 "$more" "forward object" 20
RANKS=1 EXTRA_SCENES="$more/synth_*" exec bash examples/weights/experiments/branch_20001.sh \
  $out examples/weights/default/ray_position.ckpt --data-fraction 0.23
