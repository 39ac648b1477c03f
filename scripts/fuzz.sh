#!/usr/bin/env bash
# Builds the parsers' libFuzzer harnesses (tests/fuzz; clang, AddressSanitizer + UBSan) in
# build-fuzz/ and runs each for --seconds on every core (libFuzzer's fork mode), starting from its
# committed corpus (tests/fuzz/corpus/<harness>/) and dictionary (tests/fuzz/dict/). What it finds
# goes to build-fuzz/findings/<harness>/ (crash-*, timeout-*, oom-*); the inputs that add coverage
# are minimised (-merge=1) into build-fuzz/corpus/<harness>/, and with --keep merged into the
# committed corpus. Prints a table: harness, CPU seconds (measured: the user + system time of the
# fuzzing processes, less than seconds × jobs where other work shares the cores), executions,
# coverage, corpus, and the findings of this run (earlier ones stay in the folder until removed).
#   bash scripts/fuzz.sh [--seconds N] [--jobs J] [--keep] [harness ...]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=60 jobs=$(nproc) keep=0 harnesses=()
while (($#)); do
  case $1 in
    --seconds) seconds=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --keep) keep=1; shift ;;
    -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) harnesses+=("$1"); shift ;;
  esac
done
command -v clang++ >/dev/null || { echo "fuzz.sh: clang++ not found (bash scripts/setup.sh installs it)" >&2; exit 1; }
build=build-fuzz
cmake -S . -B "$build" -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DSPARSENVS_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" >/dev/null
cmake --build "$build" -j "$jobs" >/dev/null
((${#harnesses[@]})) || for f in tests/fuzz/*_fuzz.cc; do harnesses+=("$(basename "$f" _fuzz.cc)"); done

# The longest input each harness takes: the formats' real sizes, not libFuzzer's 4 KB default.
max_len() {
  case $1 in
    exif|npy|depth|ply|furniture_archive|camera_file|cameras_json|manifest|checkpoint) echo 262144 ;;
    colmap_model) echo 1048576 ;;
    *) echo 65536 ;;
  esac
}
dictionary() {
  case $1 in
    cameras_json|camera_file|manifest) echo tests/fuzz/dict/json.dict ;;
    *) [[ -f tests/fuzz/dict/$1.dict ]] && echo "tests/fuzz/dict/$1.dict" ;;
  esac
}

printf "%-18s %8s %12s %8s %8s %9s\n" harness cpu_s executions coverage corpus findings
for h in "${harnesses[@]}"; do
  bin=$build/tests/fuzz/${h}_fuzz
  [[ -x $bin ]] || { echo "fuzz.sh: no harness '$h' (tests/fuzz/${h}_fuzz.cc)" >&2; exit 2; }
  work=$build/work/$h findings=$build/findings/$h min=$build/corpus/$h log=$build/logs/$h.log
  mkdir -p "$work" "$findings" "$(dirname "$log")"
  touch "$log.start"  # this run's findings are the files newer than this
  flags=(-max_len="$(max_len "$h")" -timeout=10 -rss_limit_mb=2560 -malloc_limit_mb=2048 -artifact_prefix="$findings/")
  dict=$(dictionary "$h" || true)
  [[ -n $dict ]] && flags+=(-dict="$dict")
  TIMEFORMAT='%U %S'
  { time ASAN_OPTIONS=detect_leaks=0:allocator_may_return_null=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
    "$bin" "${flags[@]}" -fork="$jobs" -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1 -max_total_time="$seconds" \
    "$work" "tests/fuzz/corpus/$h" >"$log" 2>&1 || true; } 2>"$log.cpu"
  cpu=$(awk '{printf "%d", $1 + $2}' "$log.cpu")
  rm -rf "$min" && mkdir -p "$min"
  "$bin" "${flags[@]}" -merge=1 "$min" "tests/fuzz/corpus/$h" "$work" >>"$log" 2>&1 || true
  ((keep)) && cp -n "$min"/* "tests/fuzz/corpus/$h/" 2>/dev/null || true
  status=$(grep -E '^#[0-9]+: cov: ' "$log" | tail -1)
  execs=$(sed -nE 's/^#([0-9]+): .*/\1/p' <<<"$status")
  cov=$(sed -nE 's/.* cov: ([0-9]+) .*/\1/p' <<<"$status")
  new=$(find "$findings" -type f -newer "$log.start" | wc -l)
  printf "%-18s %8s %12s %8s %8s %9s\n" "$h" "$cpu" "${execs:-?}" "${cov:-?}" "$(ls "$min" | wc -l)" "$new"
done
