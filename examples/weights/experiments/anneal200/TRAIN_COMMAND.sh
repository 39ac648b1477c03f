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
out=examples/weights/experiments/anneal200
bash scripts/make_synth_data.sh 20 runs/synth
bash scripts/make_synth_data.sh 200 runs/assembly200 assembly
resume=()
[[ -f $out/latest.ckpt ]] && resume=(--resume)
exec bash scripts/train_distributed.sh 1 \
  --data ../shared/data/train \
  --scene runs/synth/synth_* runs/assembly200/synth_* \
  --validation-scene beer synth_forward_000 synth_object_000 synth_assembly_000 \
  --init examples/weights/experiments/assembly200/latest.ckpt --init-adam \
  --out "$out" \
  --steps "${STEPS:-3000}" \
  --batch-rays 512 \
  --lr 5e-5 --lr-end 2.5e-5 --lr-decay-steps 3000 \
  --min-views 2 --max-views 4 \
  --max-image-size 400 \
  --data-fraction 0.23 \
  --log-every 10 --checkpoint-every 100 --validate-every 500 \
  --seed 2 "${resume[@]}"
