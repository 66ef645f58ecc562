#!/usr/bin/env bash
# Issue 7's real-imagery figure: on ../shared/datasets/caliterra, a map built from every other frame
# localizes the held-out frames (the localizer's image pipeline + PnP), scored in metres against
# their positions in a reconstruction of all 75 frames. Run by hand (about 10 minutes on 2 cores,
# most of it the two map builds; an existing full package can be reused):
#   bench/localizer/caliterra_heldout.sh [BUILD_DIR] [OUT_DIR]
#   FULL=/tmp/helimap_bench_mapbuilder/ours/caliterra.hmap bench/localizer/caliterra_heldout.sh
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
build="${1:-$root/build}"
out="${2:-/tmp/helimap_caliterra_heldout}"
images="$root/../shared/datasets/caliterra/images"
[ -d "$images" ] || { echo "caliterra not found at $images" >&2; exit 1; }
mkdir -p "$out/half_images"
full="${FULL:-$out/full.hmap}"
# Every other frame (in file-name order, i.e. flight order) goes into the map.
i=0
for f in "$images"/*.jpg; do
  if (( i % 2 == 0 )); then ln -sf "$f" "$out/half_images/$(basename "$f")"; fi
  i=$((i + 1))
done
if [ ! -f "$out/half.hmap" ]; then
  "$build/bin/mapbuilder" build --images "$out/half_images" --out "$out/half.hmap" \
    --work "$out/half.work" >"$out/half.log" 2>&1
fi
if [ ! -f "$full" ]; then
  "$build/bin/mapbuilder" build --images "$images" --out "$full" --work "$out/full.work" \
    >"$out/full.log" 2>&1
fi
"$build/bench/bench_caliterra_heldout" --full "$full" --map "$out/half.hmap" --images "$images" ${BENCH_ARGS:-} \
  --within 2
