#!/usr/bin/env bash
# The hardening half of CI (run by scripts/run_tests.sh after the ordinary tests; docs/fuzzing.md):
# one clang tree with AddressSanitizer + UndefinedBehaviorSanitizer (HELIMAP_SANITIZE=ON, every
# UBSan report fatal) and libFuzzer coverage (HELIMAP_FUZZ=ON), in which
#  - every fuzz target runs for HELIMAP_FUZZ_SECONDS (default 20) from its checked-in seed corpus
#    (tests/fuzz_corpus/<target>; CTest tests fuzz/<target>), and
#  - a chosen set of fast unit tests of the parsers, the file formats and their corruption tests
#    runs sanitized.
# One CTest run covers both, so its closing "N tests passed/failed" line and exit code are the
# verdict. The set is chosen for CI time: this adds about 7 minutes on a 2-core machine
# (docs/fuzzing.md gives the measurement).
set -euo pipefail
cd "$(dirname "$0")/.."
HARDENING_DIR=${HARDENING_DIR:-build-hardening}
FUZZ_SECONDS=${HELIMAP_FUZZ_SECONDS:-20}
JOBS=${JOBS:-$(nproc)}

FUZZERS=(fuzz_featuredb_reader fuzz_colmap_model fuzz_colmap_database fuzz_mapbuilder_inputs
  fuzz_sim_readers fuzz_localizer_io)
# CTest names of the sanitized unit tests (their targets are component_name).
SANITIZED_TESTS=(base/base_test base/skip_or_fail colmap_io/model colmap_io/database
  featuredb/package_io featuredb/corruption featuredb/atomic_write mapbuilder/telemetry)

targets=("${FUZZERS[@]}")
regex=""
for t in "${SANITIZED_TESTS[@]}"; do
  targets+=("${t/\//_}")
  regex+="${regex:+|}^${t}\$"
done
for f in "${FUZZERS[@]}"; do regex+="|^fuzz/${f}\$"; done

CC=clang CXX=clang++ cmake -S . -B "$HARDENING_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CXX_FLAGS=-gline-tables-only -DHELIMAP_FUZZ=ON -DHELIMAP_SANITIZE=ON \
  -DHELIMAP_BUILD_BENCH=OFF -DHELIMAP_FUZZ_SECONDS="$FUZZ_SECONDS" >/dev/null
cmake --build "$HARDENING_DIR" -j "$JOBS" --target "${targets[@]}"
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
ctest --test-dir "$HARDENING_DIR" --output-on-failure -j "$JOBS" -R "$regex"
