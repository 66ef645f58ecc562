#!/usr/bin/env bash
# Installs missing Debian packages, builds everything with warnings as errors, checks formatting,
# and runs every test; then the hardening stage (scripts/run_hardening.sh: every fuzz target for
# 20 s from its seed corpus and the parsers' and formats' tests under ASan + UBSan, one CTest run
# whose summary ends the output). This is the README's second command and exactly what CI runs.
# HELIMAP_HARDENING=0 skips the hardening stage (a quicker local run; CI never sets it).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install_deps.sh
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release -DHELIMAP_WERROR=ON >/dev/null
cmake --build "$BUILD_DIR" -j "$(nproc)"
./scripts/check_format.sh
ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$(nproc)"
if [[ "${HELIMAP_HARDENING:-1}" != 0 ]]; then
  ./scripts/run_hardening.sh
fi
