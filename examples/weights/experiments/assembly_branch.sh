#!/usr/bin/env bash
# A branch trained with procedural assemblies among the scenes (`synth --kind assembly`, seeds
# 0..COUNT-1, generated into SCENES; deterministic, about 4 s a scene): the branch recipe
# (branch_20001.sh, one process) over its 40 procedural scenes plus the assemblies,
# --data-fraction 0.23 keeping the real scenes at their share of the default run's steps, and
# synth_assembly_000 held back for validation. Resumes when OUT holds a checkpoint; STEPS sets the
# step to stop at (unbounded unless set); branch_20001.sh's other variables (LR, SEED) pass through,
# and SYNTH_ARGS holds further synth arguments for the assemblies (e.g. "--views 100"; none unless set).
#   bash examples/weights/experiments/assembly_branch.sh COUNT SCENES OUT INIT [further train arguments]
set -euo pipefail
cd "$(dirname "$0")/../../.."
usage="usage: assembly_branch.sh COUNT SCENES OUT INIT [train arguments]"
count=${1:?$usage} scenes=${2:?$usage} out=${3:?$usage} init=${4:?$usage}
shift 4
read -r -a synth_args <<< "${SYNTH_ARGS:-}"
bash scripts/make_synth_data.sh "$count" "$scenes" assembly 0 "${synth_args[@]}"
RANKS=1 EXTRA_SCENES="$scenes/synth_*" VALIDATION="beer synth_forward_000 synth_object_000 synth_assembly_000" \
  exec bash examples/weights/experiments/branch_20001.sh "$out" "$init" --data-fraction 0.23 "$@"
