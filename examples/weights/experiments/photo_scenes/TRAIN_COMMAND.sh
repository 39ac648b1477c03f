#!/usr/bin/env bash
# Does training on our own reconstructions of real photo collections make better weights? The
# recipe of the default's last leg (pixels400_schedule/TRAIN_COMMAND.sh: fresh Adam, the rate from
# 1e-4 to 5e-5 over 6000 steps, seed 1, one process, the 40 procedural scenes and the 200 assemblies
# at 400x400), started from the default itself (default/pixels400_schedule.ckpt), with the prepared
# photo collections' training scenes (scripts/make_photo_scenes.sh: the collections `prepare`
# accepts less the five validation ones, runs/photo_scenes/training.txt) beside the real scenes of
# ../shared/data/train. The real scenes' share of the steps doubles with their number (0.23 for the
# 12 real scenes in the default's legs, 0.46 for those 12 and the 12 photo scenes), so that each
# real scene keeps its share. Rerunning it resumes where its checkpoint stopped; STEPS sets the step
# to stop at (6000 unless set). photo_scenes2/TRAIN_COMMAND.sh reruns it with OUT (the experiment's
# folder), REAL (the folder of real-scene links) and SHARE (the real scenes' share) set.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
[[ -f runs/photo_scenes/training.txt ]] || SPARSENVS=$bin bash scripts/make_photo_scenes.sh
bash scripts/make_synth_data.sh 200 runs/assembly200_400px assembly 0 --width 400 --height 400
# One folder of the real scenes (links): the shared training scenes and the prepared photo scenes.
real=${REAL:-runs/real_scenes}
mkdir -p "$real"
for d in ../shared/data/train/*/; do ln -sfn "$(realpath "$d")" "$real/$(basename "$d")"; done
while read -r name; do ln -sfn "$(realpath "runs/photo_scenes/$name")" "$real/$name"; done < runs/photo_scenes/training.txt
out=${OUT:-examples/weights/experiments/photo_scenes}
resume=()
[[ -f $out/latest.ckpt ]] && resume=(--resume)
exec bash scripts/train_distributed.sh 1 \
  --data "$real" \
  --scene runs/synth/synth_* runs/assembly200_400px/synth_* \
  --validation-scene beer synth_forward_000 synth_object_000 synth_assembly_000 \
  --init examples/weights/default/pixels400_schedule.ckpt \
  --out "$out" \
  --steps "${STEPS:-6000}" \
  --batch-rays 512 \
  --lr 1e-4 --lr-end 5e-5 --lr-decay-steps 6000 \
  --min-views 2 --max-views 4 \
  --max-image-size 400 \
  --data-fraction "${SHARE:-0.46}" \
  --log-every 10 --checkpoint-every 100 --validate-every 500 \
  --seed 1 "${resume[@]}"
