#!/usr/bin/env bash
# The main job on the bundled default scenario, from a fresh Debian 12 machine:
#   1. install what is missing, build (Release);
#   2. simulate a Mars-yard scene (helicopter survey, rover traverse with odometry, ground truth);
#   3. build the copter-generated map from the aerial stills (features -> COLMAP -> package);
#   4. tile it (per-tile search indices, orthomosaic);
#   4b. check it against the orbital image; keep the checked map only if the check improved it;
#   5. localize the rover's traverse in the tiled map (image similarity + particle filter);
#   6. score the track against the ground truth and draw it.
# Everything lands in out/demo/ (override with DEMO_DIR); re-running reuses finished steps.
# Options: DEMO_PRESET=small|yard (default small), DEMO_TERRAIN=rich|poor|repetitive, DEMO_SEED=N.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install_deps.sh
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR" -j "$(nproc)"
BIN="$BUILD_DIR/bin"

PRESET=${DEMO_PRESET:-small}
TERRAIN=${DEMO_TERRAIN:-rich}
SEED=${DEMO_SEED:-1}
OUT=${DEMO_DIR:-out/demo}
SCENE="$OUT/scene-$PRESET-$TERRAIN-$SEED"
mkdir -p "$OUT"
export QT_QPA_PLATFORM=offscreen

step() { printf '\n== %s\n' "$*"; }

if [ ! -f "$SCENE/scene.json" ]; then
  step "simulate: $PRESET Mars-yard scene, $TERRAIN terrain, seed $SEED"
  "$BIN/simulate" scene --terrain "$TERRAIN" --seed "$SEED" --preset "$PRESET" --out "$SCENE"
fi

step "mapbuilder: aerial stills -> COLMAP -> map package"
"$BIN/mapbuilder" build --images "$SCENE/aerial/images" --out "$OUT/map.hmap" \
  --work "$OUT/map.work" --dataset-name "sim-$PRESET-$TERRAIN-$SEED"

step "tiler: tiles with prebuilt indices + orthomosaic"
"$BIN/tiler" build "$OUT/map.hmap" --out "$OUT/map_tiled.hmap" --images "$SCENE/aerial/images" \
  --ortho "$OUT/ortho"

step "check: the map against the orbital image (MST + graph edit distance; ICP where they disagree)"
# Per region: how well the map's top view agrees with the orbital image, and the correction ICP
# finds where they disagree (on this scene the GPS registration's ~6 % scale and ~4 deg rotation
# error, which a 4 m survey with 0.5 m GPS noise leaves). A correction is kept only where the
# corrected region passes; agreeing corrections are applied as one similarity (the map stays
# rigid). Exit 0: every scored region passes; 3: some region unverified (docs/geomatch.md).
# The checked map is used only when the check improved it (report: "improved": true); it is then
# tiled again (new tile cores and ortho patches from the corrected poses).
check_rc=0
"$BIN/mapbuilder" check-orbital "$OUT/map_tiled.hmap" --orbital "$SCENE/orbital/orbital.png" \
  --out "$OUT/map_checked.hmap" --report "$OUT/check.json" || check_rc=$?
if [ "$check_rc" -ne 0 ] && [ "$check_rc" -ne 3 ]; then
  echo "check-orbital failed (exit $check_rc)" >&2
  exit "$check_rc"
fi
verdict=$([ "$check_rc" -eq 0 ] && echo passed || echo unverified)
if grep -q '"improved": true' "$OUT/check.json"; then
  echo "check: map $verdict, corrected and improved: using the checked map"
  "$BIN/tiler" build "$OUT/map_checked.hmap" --out "$OUT/map_final.hmap" \
    --images "$SCENE/aerial/images" --ortho "$OUT/ortho"
else
  echo "check: map $verdict, not improved by the check: using the unchecked map"
  cp "$OUT/map_tiled.hmap" "$OUT/map_final.hmap"
fi
"$BIN/featuredb" verify "$OUT/map_final.hmap"

step "localizer: rover traverse in the map (particle filter over image similarity)"
"$BIN/localizer" sequence --map "$OUT/map_final.hmap" --camera "$SCENE/rover/cameras.json" \
  --mount "$SCENE/rover/mount.json" --images "$SCENE/rover/images" \
  --odometry "$SCENE/rover/odometry.csv" --out "$OUT/track.csv" --plot "$OUT/belief.png"

step "evaluate: track vs ground truth (map frame aligned to the world by its aerial cameras)"
"$BIN/evaluate" --truth "$SCENE" --estimate "$OUT/track.csv" --map "$OUT/map_final.hmap" \
  --plot "$OUT/track.png" --html "$OUT/report.html"

printf '\nPictures: %s (track over the orthophoto), %s (belief snapshots), %s\n' \
  "$OUT/track.png" "$OUT/belief.png" "$OUT/map.work/report.png"
