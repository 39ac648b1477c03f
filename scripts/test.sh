#!/usr/bin/env bash
# Configures, builds and runs the whole test suite. Data tests read SPARSENVS_DATA (default
# ../shared/data next to the checkout) and skip with a message when it is absent, unless
# SPARSENVS_REQUIRE_DATA=1 (as in CI) makes them fail instead.
#   bash scripts/test.sh [extra ctest arguments, e.g. -L unit]
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=$(nproc)
build=${SPARSENVS_BUILD_DIR:-build}
data=${SPARSENVS_DATA:-$(cd .. && pwd)/shared/data}
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DSPARSENVS_BUILD_TESTS=ON -DSPARSENVS_DATA_DIR="$data" >/dev/null
cmake --build "$build" -j "$jobs"
cd "$build"
SPARSENVS_DATA="$data" ctest --output-on-failure -j "$jobs" "$@"
