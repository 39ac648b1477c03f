#!/usr/bin/env bash
# Data-parallel `sparsenvs train` on this machine: N ranks on loopback (c10d TCP store + Gloo), the
# cores split evenly between them (OMP_NUM_THREADS). Rank 0 logs and writes the checkpoints in
# --out; every rank resumes from that checkpoint with --resume. The global batch is --batch-rays
# (each rank renders batch-rays / N of it).
#   bash scripts/train_distributed.sh N [train arguments, e.g. --data ../shared/data/train --out runs/ddp]
# Across machines, run `sparsenvs train ... --world-size N --rank R --master-addr HOST0 --master-port P`
# on each (or set WORLD_SIZE, RANK, MASTER_ADDR, MASTER_PORT); see docs/training.md.
# SPARSENVS=path runs that binary instead of build/'s (e.g. a copy, so that rebuilding does not
# replace the program of a run in progress).
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:?usage: train_distributed.sh N [train arguments]}
shift
port=${MASTER_PORT:-29500}
threads=$(( $(nproc) / n > 0 ? $(nproc) / n : 1 ))
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
pids=()
trap 'kill "${pids[@]}" 2>/dev/null || true' INT TERM
for ((rank = n - 1; rank >= 0; rank--)); do
  OMP_NUM_THREADS=$threads "$bin" train "$@" --world-size "$n" --rank "$rank" \
    --master-addr 127.0.0.1 --master-port "$port" &
  pids+=($!)
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=$?; done
exit $status
