#!/usr/bin/env bash
# Step time of data-parallel training against one process, side by side in one run: 1 rank with
# every core (its rays spread over the threads, the default, then on one graph: --step-threads 1),
# 1 rank with one thread, then 2 ranks with half the cores each (same global batch, same network
# as the shipped weights' run). Seconds per step from the training log between steps 10 and --steps (the warm-up
# and scene loading left out). Writes CSV (default runs/bench/distributed.csv):
#   ranks,threads_per_rank,step_threads,batch_rays,steps_timed,seconds_per_step,ratio_to_one_rank
#   bash scripts/bench_distributed.sh [out.csv] [scene folder = ../shared/data/train/beer] [steps = 40]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/bench/distributed.csv}
scene=${2:-${SPARSENVS_DATA:-../shared/data}/train/beer}
steps=${3:-40}
cores=$(nproc)
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$(dirname "$out")"
common=(--data "" --scene "$scene" --validation-scene none --steps "$steps" --batch-rays 512 --max-image-size 400
        --net.coarse_samples 32 --net.fine_samples 32 --log-every 10 --checkpoint-every 1000 --validate-every 100000)
per_step() {  # seconds per step between step 10 and the last logged step
  awk -F, 'NR > 1 { s[$1] = $5; last = $1 } END { printf "%.3f", (s[last] - s[10]) / (last - 10) }' "$1"
}
OMP_NUM_THREADS=$cores "$bin" train "${common[@]}" --out "$tmp/one" > "$tmp/one.log"
one=$(per_step "$tmp/one/train_log.csv")
OMP_NUM_THREADS=$cores "$bin" train "${common[@]}" --step-threads 1 --out "$tmp/one_graph" > "$tmp/one_graph.log"
one_graph=$(per_step "$tmp/one_graph/train_log.csv")
OMP_NUM_THREADS=1 "$bin" train "${common[@]}" --out "$tmp/one_thread" > "$tmp/one_thread.log"
one_thread=$(per_step "$tmp/one_thread/train_log.csv")
MASTER_PORT=${MASTER_PORT:-29531} bash scripts/train_distributed.sh 2 "${common[@]}" --out "$tmp/two" > "$tmp/two.log"
two=$(per_step "$tmp/two/train_log.csv")
{
  ratio() { awk -v a="$1" -v b="$one" 'BEGIN { printf "%.3f", a / b }'; }
  echo "ranks,threads_per_rank,step_threads,batch_rays,steps_timed,seconds_per_step,ratio_to_one_rank"
  echo "1,$cores,$cores,512,$((steps - 10)),$one,1.000"
  echo "1,$cores,1,512,$((steps - 10)),$one_graph,$(ratio "$one_graph")"
  echo "1,1,1,512,$((steps - 10)),$one_thread,$(ratio "$one_thread")"
  echo "2,$(( cores / 2 > 0 ? cores / 2 : 1 )),$(( cores / 2 > 0 ? cores / 2 : 1 )),512,$((steps - 10)),$two,$(ratio "$two")"
} > "$out"
cat "$out"
