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
photo=$(wc -l < runs/photo_scenes/training.txt)
share=$(python3 -c "print(round(0.23 * (12 + $photo) / 12, 3))")
echo "photo_scenes2: $photo photo scenes beside the 12 real ones; the real scenes' share of the steps $share" >&2
OUT=examples/weights/experiments/photo_scenes2 REAL=runs/real_scenes2 SHARE=$share \
  exec bash examples/weights/experiments/photo_scenes/TRAIN_COMMAND.sh
