#!/usr/bin/env bash
# Configures, builds and runs the whole test suite. Data tests read SPARSENVS_DATA (default
# ../shared/data next to the checkout) and skip with a message when it is absent, unless
# SPARSENVS_REQUIRE_DATA=1 (as in CI) makes them fail instead.
# Then the parser and pipeline tests are rebuilt with AddressSanitizer + UndefinedBehaviorSanitizer
# (-O1, errors fatal) in build-asan/ and run again there: the io library's tests (images, EXIF,
# .npy, COLMAP models, JSON formats, workspace files, GIF) and the pipeline's units that read files
# (the furniture catalogue reader, the rasteriser, checkpoints). Left out there: the data, colmap,
# stability, network, training, stage and CLI suites, which run in the first pass.
# SPARSENVS_SKIP_SANITIZERS=1 skips the second pass.
#   bash scripts/test.sh [extra ctest arguments, e.g. -L unit]
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
jobs=$(nproc)
build=${SPARSENVS_BUILD_DIR:-build}
data=${SPARSENVS_DATA:-$(cd .. && pwd)/shared/data}
phase() { echo "test.sh: $1 took $((SECONDS - phase_start)) s"; phase_start=$SECONDS; }
phase_start=$SECONDS
bash scripts/configure.sh "$build" -DCMAKE_BUILD_TYPE=Release -DSPARSENVS_BUILD_TESTS=ON -DSPARSENVS_DATA_DIR="$data" >/dev/null
cmake --build "$build" -j "$jobs"
binary=$(cd "$build" && pwd)/pipeline/cli/sparsenvs
phase "the build"
cd "$build"
SPARSENVS_DATA="$data" ctest --output-on-failure -j "$jobs" "$@"
phase "the tests"
[[ "${SPARSENVS_SKIP_SANITIZERS:-0}" == 1 ]] && exit 0
cd "$root"
# The sanitized tests, and the test binaries that hold them (tests/CMakeLists.txt: one per folder):
# what reads files and user input (io's parsers, photos, COLMAP models and databases, workspace
# manifests and locks, the furniture catalogues and meshes, checkpoints and scenes as tensors, depth maps and PLY, and the
# fuzz corpus replayed through every parser). Tests that run the binary run the first pass's.
# The network, training, stage and CLI tests run in the first pass only: with them sanitized too,
# and the binary, a clean-clone CI took over 20 minutes (docs/testing.md has the figures).
sanitized=(camera_test npy_test colmap_model_test image_io_test scene_formats_test workspace_test gif_test depth_io_test
           photos_test metrics_test plot_test stage_test pose_error_test normalize_test few_view_sfm_test import_test synth_test mesh_test
           furniture_test checkpoint_test tensor_bridge_test training_data_test render_image_test corpus_replay_test)
binaries=(io_tests common_tests sfm_tests datagen_tests render_tests fuzz_tests)
asan=${SPARSENVS_ASAN_BUILD_DIR:-build-asan}
bash scripts/configure.sh "$asan" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1" -DSPARSENVS_SANITIZE=ON \
  -DSPARSENVS_BUILD_TESTS=ON -DSPARSENVS_DATA_DIR="$data" -DSPARSENVS_TEST_BINARY="$binary" >/dev/null
cmake --build "$asan" -j "$jobs" --target "${binaries[@]}"
phase "the sanitized build"
cd "$asan"
pattern="^($(IFS='|'; echo "${sanitized[*]}"))\$"
# Leak checking is off: LibTorch's process-lifetime allocations would drown real reports.
ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 SPARSENVS_DATA="$data" \
  ctest --output-on-failure -j "$jobs" -R "$pattern"
phase "the sanitized tests"
