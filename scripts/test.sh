#!/usr/bin/env bash
# Configures, builds and runs the whole test suite. Data tests read SPARSENVS_DATA (default
# ../shared/data next to the checkout) and skip with a message when it is absent, unless
# SPARSENVS_REQUIRE_DATA=1 (as in CI) makes them fail instead.
# Then the parsers (the io library: images, EXIF, .npy, COLMAP models, JSON formats, workspace
# files, GIF) are rebuilt with AddressSanitizer + UndefinedBehaviorSanitizer in build-asan/ and
# their tests run again there; SPARSENVS_SKIP_SANITIZERS=1 skips that pass.
#   bash scripts/test.sh [extra ctest arguments, e.g. -L unit]
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
jobs=$(nproc)
build=${SPARSENVS_BUILD_DIR:-build}
data=${SPARSENVS_DATA:-$(cd .. && pwd)/shared/data}
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DSPARSENVS_BUILD_TESTS=ON -DSPARSENVS_DATA_DIR="$data" >/dev/null
cmake --build "$build" -j "$jobs"
cd "$build"
SPARSENVS_DATA="$data" ctest --output-on-failure -j "$jobs" "$@"
[[ "${SPARSENVS_SKIP_SANITIZERS:-0}" == 1 ]] && exit 0
cd "$root"
parsers=(camera_test npy_test colmap_model_test image_io_test scene_formats_test workspace_test gif_test)
asan=${SPARSENVS_ASAN_BUILD_DIR:-build-asan}
cmake -S . -B "$asan" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSPARSENVS_SANITIZE=ON -DSPARSENVS_BUILD_TESTS=ON -DSPARSENVS_DATA_DIR="$data" >/dev/null
cmake --build "$asan" -j "$jobs" --target "${parsers[@]}"
cd "$asan"
pattern="^($(IFS='|'; echo "${parsers[*]}"))\$"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 SPARSENVS_DATA="$data" \
  ctest --output-on-failure -j "$jobs" -R "$pattern"
