#!/usr/bin/env bash
# Runs one libFuzzer target for a fixed time from a seed corpus; CTest's fuzz/<target> tests call
# it (helimap_add_fuzzer in cmake/HelimapHelpers.cmake, docs/fuzzing.md).
#
#   scripts/run_fuzzer.sh FUZZER SEED_DIR WORK_DIR SECONDS
#
# The seed corpus (checked in, tests/fuzz_corpus/<target>) is only read; new inputs go to WORK_DIR,
# which is emptied first so that a run does not depend on the previous one. Exits non-zero when the
# fuzzer finds a crash, a sanitizer report, a leak, a timeout or an out-of-memory input, and then
# prints the reproducer's path.
set -euo pipefail
fuzzer=$1 seeds=$2 work=$3 seconds=$4
rm -rf "$work"
mkdir -p "$work/corpus" "$work/artifacts"
set +e
"$fuzzer" -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=20 -print_final_stats=1 \
  -artifact_prefix="$work/artifacts/" "$work/corpus" "$seeds" 2>"$work/log"
rc=$?
set -e
grep -E '^(#[0-9]+.*DONE|stat::number_of_executed_units|stat::average_exec_per_sec|INFO: seed corpus)' \
  "$work/log" || true
if [[ $rc -ne 0 ]]; then
  tail -n 60 "$work/log"
  echo "$(basename "$fuzzer"): FAILED (exit $rc); reproduce with: $fuzzer $(ls "$work"/artifacts/* 2>/dev/null | head -1)"
  exit 1
fi
echo "$(basename "$fuzzer"): no finding in ${seconds} s"
