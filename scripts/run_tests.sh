#!/usr/bin/env bash
# Installs missing Debian packages, builds everything with warnings as errors, checks formatting,
# and runs every test. This is the README's second command and exactly what CI runs.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install_deps.sh
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release -DHELIMAP_WERROR=ON >/dev/null
cmake --build "$BUILD_DIR" -j "$(nproc)"
./scripts/check_format.sh
ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$(nproc)"
