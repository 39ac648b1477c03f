#!/usr/bin/env bash
# The default's own run (assembly200/TRAIN_COMMAND.sh: from default/assembly.ckpt, fresh Adam, the
# rate from 1e-4 to 5e-5 over 6000 steps, seed 1) over the 200 assemblies rendered at 400x400
# (`synth --width 400 --height 400`, the scenes pixels400 trained on, in runs/assembly200_400px).
# pixels400 trained on from the default at a held 5e-5; measured against control200 (the same steps
# over the unchanged 200x200 assemblies) it was the one data change higher on lego (+0.06 dB on the
# first five views, +0.11 on all 25) and on the held-out objects (+0.58), while the held rate itself
# cost lego against the default. The question: do 400-px assemblies, trained on with the schedule
# the default had, make a default that beats it? Its step 6000 is the default now
# (default/pixels400_schedule.ckpt, DEFAULT_COMMAND.sh's last leg). Rerunning it resumes where its
# checkpoint stopped; STEPS sets the step to stop at (6000 unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
SYNTH_ARGS="--width 400 --height 400" STEPS=${STEPS:-6000} exec bash examples/weights/experiments/assembly_branch.sh 200 \
  runs/assembly200_400px examples/weights/experiments/pixels400_schedule examples/weights/default/assembly.ckpt
