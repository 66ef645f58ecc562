#!/usr/bin/env bash
# Builds a copter-generated map from the Caliterra drone survey (75 geotagged JPEGs) and prints
# where the package and the report are. Run from anywhere after building the project:
#   examples/build_map/run.sh [BUILD_DIR] [OUT_DIR]
# A second run with the same arguments resumes from the last completed stage (seconds).
# Other inputs:
#   mapbuilder build --images SCENE/aerial/images --out map.hmap        (simulator scene: picks up
#       SCENE/aerial/cameras.json and gps.csv; add --ellipsoid mars for a Mars scene)
#   mapbuilder build --video SCENE/aerial/video.mp4 --out map.hmap      (keyframes + telemetry)
#   mapbuilder build --images DIR --no-gps --flying-height 5 --out map.hmap   (no GPS: metric
#       scale from the flying height)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
build="${1:-$root/build}"
out="${2:-/tmp/helimap_example}"
images="$root/../shared/datasets/caliterra/images"
if [ ! -d "$images" ]; then
  echo "caliterra images not found at $images" >&2
  exit 1
fi
mkdir -p "$out"
"$build/bin/mapbuilder" build --images "$images" --out "$out/caliterra.hmap" \
  --work "$out/caliterra.work" --dataset-name caliterra
echo "top view of cameras and landmarks: $out/caliterra.work/report.png"
