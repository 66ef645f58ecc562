#!/usr/bin/env bash
# Issue 14 item 4: the README's chain on many simulated scenes, one table row per scene.
#
#   simulate scene -> mapbuilder build -> tiler build -> localizer sequence -> evaluate
#
# (the orbital check of run_demo.sh is skipped: evaluate aligns the map frame to the world through
# the aerial cameras, so the map's GPS registration error does not count against the localizer).
#
# Usage: bench/localizer/accuracy_sweep.sh [SPEC ...]
#   SPEC = preset:terrain:seed[:az,el]   e.g. small:rich:1, small:poor:3, small:rich:2:200,35
#          (az,el = the traverse's sun in degrees; the flight keeps the preset's 135,40)
#   No SPEC: the full list of 24 scenes (small x rich/poor/repetitive x seeds 1-4, small rich
#   seeds 1-4 under the suns 160,50 and 200,35, yard rich seeds 1-4); SUBSET=quick runs 9 small
#   ones (rich seeds 1-3, poor 1-3, repetitive 1-3).
# Environment:
#   BIN=build/bin        the CLIs (simulate, mapbuilder, tiler, localizer, evaluate)
#   WORK=/tmp/helimap_sweep   scenes and maps, kept between runs (finished steps are skipped)
#   TAG=run              names this run's track/evaluation files, so that two builds of the
#                        localizer can be compared on the same scenes and maps
#   LOCALIZER_ARGS=      extra arguments of `localizer sequence` (e.g. "--seed 2")
#   LOCALIZER=BIN/localizer   the localizer CLI (another build's, for a before/after table)
# Prints per scene: updates to converge, wrong convergence, recall after convergence at
# (0.25 m, 2 deg), (0.5 m, 5 deg), (5 m, 10 deg), heading median / p95 after convergence, position
# median after convergence, ms per frame (localizer sequence wall time / frames, map open
# included); then the worst case over the scenes. The table is also written to
# WORK/table_TAG.txt.
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${BIN:-build/bin}
WORK=${WORK:-/tmp/helimap_sweep}
TAG=${TAG:-run}
LOCALIZER_ARGS=${LOCALIZER_ARGS:-}
LOCALIZER=${LOCALIZER:-$BIN/localizer}
mkdir -p "$WORK"

specs=("$@")
if [ ${#specs[@]} -eq 0 ]; then
  if [ "${SUBSET:-}" = quick ]; then
    for t in rich poor repetitive; do for s in 1 2 3; do specs+=("small:$t:$s"); done; done
  else
    for t in rich poor repetitive; do for s in 1 2 3 4; do specs+=("small:$t:$s"); done; done
    for sun in 160,50 200,35; do for s in 1 2 3 4; do specs+=("small:rich:$s:$sun"); done; done
    for s in 1 2 3 4; do specs+=("yard:rich:$s"); done
  fi
fi

run() {  # Runs a step, its output to a log; on failure prints the log's tail.
  local log=$1
  shift
  if ! "$@" >"$log" 2>&1; then
    echo "FAILED: $* (log $log)" >&2
    tail -5 "$log" >&2
    return 1
  fi
}

rows=()
for spec in "${specs[@]}"; do
  IFS=: read -r preset terrain seed sun <<<"$spec"
  name="${preset}_${terrain}_${seed}"
  sun_args=()
  if [ -n "${sun:-}" ]; then
    name="${name}_sun${sun/,/_}"
    sun_args=(--rover-sun "$sun")
  fi
  dir="$WORK/$name"
  mkdir -p "$dir"
  if [ ! -f "$dir/scene/scene.json" ]; then
    echo "[$name] simulate" >&2
    run "$dir/simulate.log" "$BIN/simulate" scene --preset "$preset" --terrain "$terrain" \
      --seed "$seed" "${sun_args[@]}" --no-video --out "$dir/scene" || continue
  fi
  # The flight (so the map) of a sun-changed scene is its base scene's: build it once there.
  map_dir="$WORK/${preset}_${terrain}_${seed}"
  if [ ! -f "$map_dir/map_tiled.hmap" ]; then
    if [ ! -f "$map_dir/scene/scene.json" ]; then
      run "$map_dir/simulate.log" "$BIN/simulate" scene --preset "$preset" --terrain "$terrain" \
        --seed "$seed" --no-video --out "$map_dir/scene" || continue
    fi
    echo "[$name] mapbuilder + tiler" >&2
    run "$map_dir/mapbuilder.log" "$BIN/mapbuilder" build --images "$map_dir/scene/aerial/images" \
      --out "$map_dir/map.hmap" --work "$map_dir/map.work" || continue
    run "$map_dir/tiler.log" "$BIN/tiler" build "$map_dir/map.hmap" --out "$map_dir/map_tiled.hmap" \
      || continue
  fi
  echo "[$name] localizer sequence ($TAG)" >&2
  t0=$(date +%s.%N)
  # shellcheck disable=SC2086
  run "$dir/localizer_$TAG.log" "$LOCALIZER" sequence --map "$map_dir/map_tiled.hmap" \
    --camera "$dir/scene/rover/cameras.json" --mount "$dir/scene/rover/mount.json" \
    --images "$dir/scene/rover/images" --odometry "$dir/scene/rover/odometry.csv" \
    --out "$dir/track_$TAG.csv" $LOCALIZER_ARGS || continue
  t1=$(date +%s.%N)
  echo "$t0 $t1" >"$dir/time_$TAG.txt"
  if ! "$BIN/evaluate" --truth "$dir/scene" --estimate "$dir/track_$TAG.csv" \
    --map "$map_dir/map_tiled.hmap" --json >"$dir/evaluate_$TAG.json" 2>"$dir/evaluate_$TAG.log"; then
    echo "FAILED: evaluate on $name (log $dir/evaluate_$TAG.log)" >&2
    continue
  fi
  rows+=("$name $dir")
done

printf '%s\n' "${rows[@]}" | python3 bench/localizer/accuracy_table.py "$TAG" | tee "$WORK/table_$TAG.txt"
