#!/usr/bin/env bash
# The recipe every branch of the shipped step-20001 weights trains with (grown_20001, mirror_20001,
# features_20001): the default run's data, draws and batch, the rate from 1e-4 to the floor 5e-5
# over 6000 steps, seed 1, so that the branches compare with each other and with the default run's
# steps 14000-20001 (its rate fell from 1.0e-4 to 5e-5). Resumes when OUT holds a checkpoint.
#   [RANKS=N] bash examples/weights/experiments/branch_20001.sh OUT INIT [further train arguments]
# RANKS: data-parallel processes (2, the default, is what the earlier branches ran; 1 is one process
# whose steps spread their rays over both threads, the same batches at 0.75 of the step time).
# EXTRA_SCENES: further training scene folders (globs) beside the procedural ones.
# VIEWS: the sources per step as MIN MAX (2 4, the default run's, unless set); SEED: 1 unless set.
# LR: the rate as START END DECAY_STEPS (1e-4 5e-5 6000, the recipe's, unless set).
# VALIDATION: the validation scenes (beer synth_forward_000 synth_object_000 unless set).
# STEPS: the step to stop at (200000, beyond any session, unless set: the branches run until stopped).
set -euo pipefail
cd "$(dirname "$0")/../../.."
out=${1:?usage: branch_20001.sh OUT INIT [train arguments]}
init=${2:?usage: branch_20001.sh OUT INIT [train arguments]}
shift 2
read -r min_views max_views <<< "${VIEWS:-2 4}"
read -r lr lr_end lr_steps <<< "${LR:-1e-4 5e-5 6000}"
bash scripts/make_synth_data.sh 20 runs/synth
resume=()
[[ -f $out/latest.ckpt ]] && resume=(--resume)
exec bash scripts/train_distributed.sh "${RANKS:-2}" \
  --data ../shared/data/train \
  --scene runs/synth/synth_* ${EXTRA_SCENES:-} \
  --validation-scene ${VALIDATION:-beer synth_forward_000 synth_object_000} \
  --init "$init" \
  --out "$out" \
  --steps "${STEPS:-200000}" \
  --batch-rays 512 \
  --lr "$lr" --lr-end "$lr_end" --lr-decay-steps "$lr_steps" \
  --min-views "${min_views}" --max-views "${max_views}" \
  --max-image-size 400 \
  --log-every 10 --checkpoint-every 100 --validate-every 500 \
  --seed "${SEED:-1}" "$@" "${resume[@]}"
