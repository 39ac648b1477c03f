#!/usr/bin/env bash
# What share of the steps should the real scenes get once the photo scenes are among them? The
# photo-scenes recipe (photo_scenes/TRAIN_COMMAND.sh: from the default, fresh Adam, the rate from
# 1e-4 towards 5e-5 over 6000 steps, seed 1, one process, the 40 procedural scenes and the 200
# assemblies at 400x400 for the other steps) with every training photo scene `prepare` accepts
# (runs/photo_scenes/training.txt) beside the real scenes of ../shared/data/train, for the first
# STEPS steps of that schedule (2000 unless set), at the share SHARE of the steps (the real scenes
# together). Usage: SHARE=0.95 [STEPS=6000] bash TRAIN_COMMAND.sh. The run's checkpoint stays in
# runs/photo_share/share_<SHARE>/ (not committed); its log and curve are copied beside this command
# when it ends. Rerunning it resumes where the checkpoint stopped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
share=${SHARE:?set SHARE, the share of the steps for the real scenes}
run=runs/photo_share/share_$share
OUT=$run REAL=runs/real_scenes_share SHARE=$share STEPS=${STEPS:-2000} \
  bash examples/weights/experiments/photo_scenes/TRAIN_COMMAND.sh
here=examples/weights/experiments/photo_share/share_$share
mkdir -p "$here"
cp "$run/train_log.csv" "$run/training_curve.png" "$here/"
