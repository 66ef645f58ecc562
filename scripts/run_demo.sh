#!/usr/bin/env bash
# The main job on the bundled default scenario, from a fresh Debian 12 machine:
#   1. install what is missing, build (Release);
#   2. simulate a Mars-yard scene (helicopter survey, rover traverse with odometry, ground truth);
#   3. build the copter-generated map from the aerial stills (features -> COLMAP -> package);
#   4. tile it (per-tile search indices, orthomosaic);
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
"$BIN/featuredb" verify "$OUT/map_tiled.hmap"

step "check: the map against the orbital image (MST + graph edit distance; ICP where they disagree)"
# Reports per region how well the map's top view agrees with the orbital image and the correction
# ICP finds (here: the GPS registration's scale and rotation error); the corrected package is
# written beside the map (re-tile it before use; the traverse below uses the map as built).
"$BIN/mapbuilder" check-orbital "$OUT/map_tiled.hmap" --orbital "$SCENE/orbital/orbital.png" \
  --out "$OUT/map_checked.hmap"

step "localizer: rover traverse in the tiled map (particle filter over image similarity)"
"$BIN/localizer" sequence --map "$OUT/map_tiled.hmap" --camera "$SCENE/rover/cameras.json" \
  --mount "$SCENE/rover/mount.json" --images "$SCENE/rover/images" \
  --odometry "$SCENE/rover/odometry.csv" --out "$OUT/track.csv" --plot "$OUT/belief.png"

step "evaluate: track vs ground truth (map frame aligned to the world by its aerial cameras)"
"$BIN/evaluate" --truth "$SCENE" --estimate "$OUT/track.csv" --map "$OUT/map_tiled.hmap" \
  --plot "$OUT/track.png" --html "$OUT/report.html"

printf '\nPictures: %s (track over the orthophoto), %s (belief snapshots), %s\n' \
  "$OUT/track.png" "$OUT/belief.png" "$OUT/map.work/report.png"
