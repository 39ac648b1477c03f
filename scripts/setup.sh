#!/usr/bin/env bash
# Installs every Debian package sparsenvs needs to build, test and run. Idempotent.
#   bash scripts/setup.sh             build + run + test dependencies
#   bash scripts/setup.sh --training  also the packages only training-data generation needs
#   bash scripts/setup.sh --fuzzing   also clang and its libFuzzer runtime (scripts/fuzz.sh)
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config git
  libeigen3-dev
  libopencv-dev
  libexiv2-dev
  libsqlite3-dev
  nlohmann-json3-dev
  libboost-program-options-dev
  libceres-dev
  libtorch-dev
  libgloo-dev
  # Mesh loading (OBJ/MTL) and zip archives for the furniture training scenes (pipeline/datagen/furniture.cc).
  libassimp-dev libzip-dev
  # LibTorch runs ~3x slower on the ATLAS BLAS that colmap pulls in; this one wins the alternative.
  # (libopenblas0 is the name the .deb's shared-library dependency gives it: CMakeLists.txt, CPack.)
  libopenblas0-pthread libopenblas0
  googletest libgtest-dev libgmock-dev
  colmap
  ffmpeg
  # The splat viewer's test loads the page in headless Chromium (tests/pipeline/stages/splat_viewer_test.cc).
  chromium
  # The manual page's test formats it with groff (tests/pipeline/cli/cli_test.cc).
  groff-base
)
if [[ "${1:-}" == "--training" ]]; then
  # The Sweet Home 3D furniture catalogues (125 MB) that scripts/make_furniture_data.sh renders.
  packages+=(sweethome3d-furniture)
fi
if [[ "${1:-}" == "--fuzzing" ]]; then
  # The parsers' fuzz harnesses build with clang's libFuzzer and sanitizers (scripts/fuzz.sh).
  packages+=(clang libclang-rt-dev)
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi

if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  $SUDO apt-get update
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
else
  echo "setup: all ${#packages[@]} packages already installed"
fi

# Make sure the pthread OpenBLAS is the selected BLAS/LAPACK provider, not ATLAS or the reference one.
arch=$(dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || echo x86_64-linux-gnu)
for alt in "libblas.so.3-$arch" "liblapack.so.3-$arch"; do
  target=$(update-alternatives --list "$alt" 2>/dev/null | grep openblas-pthread | head -n1 || true)
  if [[ -n "$target" ]]; then $SUDO update-alternatives --set "$alt" "$target" >/dev/null; fi
done
echo "setup: done"
