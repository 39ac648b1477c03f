#!/usr/bin/env bash
# The photo-scenes experiment (photo_scenes/TRAIN_COMMAND.sh) again, with the collections that
# `prepare` accepts since its second attempt (denser features, a relaxed initial pair): 24 training
# photo scenes instead of 12, the validation five unchanged. The rest is that recipe: the default's
# last leg (fresh Adam, the rate from 1e-4 to 5e-5 over 6000 steps, seed 1, one process, the 40
# procedural scenes and the 200 assemblies at 400x400), started from the default itself
# (default/pixels400_schedule.ckpt), with the prepared photo collections' training scenes
# (runs/photo_scenes/training.txt) beside the real scenes of ../shared/data/train. The real scenes'
# share of the steps grows with their number so that each real scene keeps the share it has in the
# default's legs (0.23 for 12): 0.23 x (12 + N) / 12 for N photo scenes, 0.69 for 24. Rerunning it
# resumes where its checkpoint stopped; STEPS sets the step to stop at (6000 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
[[ -f runs/photo_scenes/training.txt ]] || SPARSENVS=$bin bash scripts/make_photo_scenes.sh
bash scripts/make_synth_data.sh 200 runs/assembly200_400px assembly 0 --width 400 --height 400
# One folder of the real scenes (links): the shared training scenes and the prepared photo scenes.
real=runs/real_scenes2
mkdir -p "$real"
for d in ../shared/data/train/*/; do ln -sfn "$(realpath "$d")" "$real/$(basename "$d")"; done
while read -r name; do ln -sfn "$(realpath "runs/photo_scenes/$name")" "$real/$name"; done < runs/photo_scenes/training.txt
out=examples/weights/experiments/photo_scenes2
photo=$(wc -l < runs/photo_scenes/training.txt)
share=$(python3 -c "print(round(0.23 * (12 + $photo) / 12, 3))")
echo "photo_scenes2: $photo photo scenes beside the 12 real ones; the real scenes' share of the steps $share" >&2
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
  --data-fraction "$share" \
  --log-every 10 --checkpoint-every 100 --validate-every 500 \
  --seed 1 "${resume[@]}"
