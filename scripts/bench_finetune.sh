#!/usr/bin/env bash
# Fine-tune step time with a step's rays on one graph (--step-threads 1, as before the option)
# against spread over LibTorch's threads (--step-threads 0, the default), with the feature net
# learning and frozen, alternated (1, 0, 1, 0) on fresh copies of one workspace after `infer`.
# Seconds per step from the training log between step 10 and --steps (start-up left out).
# Writes CSV (default runs/bench/finetune.csv):
#   features,step_threads,run,steps_timed,seconds_per_step,last_logged_psnr
#   bash scripts/bench_finetune.sh WORKSPACE [out.csv] [steps = 30]
set -euo pipefail
cd "$(dirname "$0")/.."
ws=${1:?usage: bench_finetune.sh WORKSPACE [out.csv] [steps]}
out=${2:-runs/bench/finetune.csv}
steps=${3:-30}
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$(dirname "$out")"
echo "features,step_threads,run,steps_timed,seconds_per_step,last_logged_psnr" > "$tmp/out.csv"
for features in learning frozen; do
  extra=()
  [ "$features" = frozen ] && extra=(--freeze-features)
  for run in 1 2; do
    for threads in 1 0; do
      rm -rf "$tmp/ws"
      cp -r "$ws" "$tmp/ws"
      rm -rf "$tmp/ws/model/finetune"
      "$bin" finetune --workspace "$tmp/ws" --steps "$steps" --step-threads "$threads" "${extra[@]}" > "$tmp/log"
      awk -F, -v f="$features" -v t="$threads" -v r="$run" 'NR > 1 { s[$1] = $5; p = $3; last = $1 }
        END { printf "%s,%s,%s,%d,%.3f,%.2f\n", f, t, r, last - 10, (s[last] - s[10]) / (last - 10), p }' \
        "$tmp/ws/model/finetune/train_log.csv" >> "$tmp/out.csv"
    done
  done
done
mv "$tmp/out.csv" "$out"
cat "$out"
