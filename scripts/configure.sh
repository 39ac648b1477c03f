#!/usr/bin/env bash
# Configures a build folder (from the repository root): with Ninja where it is installed
# (scripts/setup.sh installs it), unless the folder was configured before, whose generator CMake
# keeps. Ninja compiles the files of every target on all cores at once, where make waits for a
# library to be built before it compiles the next target's files: the binary built in 238 s
# instead of 285 s (-j2, fresh folders, one after the other).
#   bash scripts/configure.sh BUILD_DIR [cmake arguments]
set -euo pipefail
dir=$1
shift
generator=()
if [[ ! -f "$dir/CMakeCache.txt" ]] && command -v ninja >/dev/null; then generator=(-G Ninja); fi
exec cmake -S . -B "$dir" "${generator[@]}" "$@"
