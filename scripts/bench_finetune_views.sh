#!/usr/bin/env bash
# Held-out views after a fine-tune against none: copies a workspace that `run --holdout ...` left
# (sfm, register, infer, render and eval done), fine-tunes the copy with the given options, renders
# its held-out stills again and scores them. Appends one CSV row (default runs/bench/finetune_views.csv):
#   scene,label,steps,finetune_s,s_per_1k_steps,kept,patch_base_db,patch_finetuned_db,psnr,ssim,psnr_none,ssim_none,options
#   bash scripts/bench_finetune_views.sh WORKSPACE LABEL [out.csv] -- FINETUNE_OPTIONS...
# The fine-tuned weights are scored whatever the held-out check decides (--keep finetuned is
# added), so that a row shows what they do; `kept` is what the check said.
set -euo pipefail
cd "$(dirname "$0")/.."
ws=${1:?usage: bench_finetune_views.sh WORKSPACE LABEL [out.csv] -- FINETUNE_OPTIONS...}
label=${2:?label}
shift 2
out=runs/bench/finetune_views.csv
if [ $# -gt 0 ] && [ "$1" != "--" ]; then out=$1; shift; fi
[ "${1:-}" = "--" ] && shift
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
[ -s "$ws/metrics/metrics.json" ] || { echo "bench_finetune_views: $ws/metrics/metrics.json: missing; run \`sparsenvs run ... --holdout ...\` first" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cp -r "$ws" "$tmp/ws"
rm -rf "$tmp/ws/model/finetune"
mkdir -p "$(dirname "$out")"
[ -s "$out" ] || echo "scene,label,steps,finetune_s,s_per_1k_steps,kept,patch_base_db,patch_finetuned_db,psnr,ssim,psnr_none,ssim_none,options" > "$out"
start=$(date +%s)
"$bin" finetune --workspace "$tmp/ws" "$@" > "$tmp/finetune.log" 2>&1 || { cat "$tmp/finetune.log" >&2; exit 1; }
end=$(date +%s)
kept=$(grep -o '^finetune: kept the [a-z-]*' "$tmp/finetune.log" | awk '{print $4}' || true)
patch=$(grep '^finetune: held-out patch all' "$tmp/finetune.log" | awk '{print $8 "," $11}' || true)
[ -n "$patch" ] || patch=","
per1k=$(grep -o '[0-9]* s per 1k steps' "$tmp/finetune.log" | awk '{print $1}' || true)
steps=$(grep -o '^finetune: [0-9]* steps' "$tmp/finetune.log" | awk '{print $2}' || true)
"$bin" finetune --workspace "$tmp/ws" "$@" --keep finetuned > /dev/null 2>&1
"$bin" render --workspace "$tmp/ws" --path-frames 0 > "$tmp/render.log" 2>&1
"$bin" eval --workspace "$tmp/ws" > "$tmp/eval.log" 2>&1
score() { sed -n 's/.*PSNR \([0-9.]*\) dB, SSIM \([0-9.]*\).*/\1,\2/p' "$1" | tail -n1; }
# metrics.json's keys are sorted: the last "psnr" and "ssim" are the means (per_view comes first).
last() { grep -o "\"$1\": [0-9.]*" "$ws/metrics/metrics.json" | tail -n1 | awk '{print $2}'; }
none=$(printf "%.2f,%.3f" "$(last psnr)" "$(last ssim)")
printf "%s,%s,%s,%d,%s,%s,%s,%s,%s,\"%s\"\n" "$(basename "$ws")" "$label" "$steps" "$((end - start))" "$per1k" "${kept:-}" \
  "$patch" "$(score "$tmp/eval.log")" "$none" "$*" >> "$out"
tail -n1 "$out"
