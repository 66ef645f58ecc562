#!/usr/bin/env bash
# Issue 7's benchmark: our localizer beside COLMAP 3.8's image_registrator, registering the same
# held-out 640x480 aerial queries into the same ~1400-image aerial map, one core each; prints one
# table (docs/localizer.md, "Benchmark against COLMAP image_registrator"). Run by hand:
#   bench/localizer/registrator_bench.sh [BUILD_DIR] [OUT_DIR]
# Environment: SURVEY_SIDE (m, 96 -> ~1400 stills; 68 -> ~700), QUERIES (24), NEIGHBORS (map pairs
# per still, 8), NEAREST (map stills matched per query, 10), SEED (1), PREP_THREADS (threads for
# the untimed map preparation, 2), CHECKS (kd-tree checks of our search, 64 = the localizer's
# default), MAX_FEATURES (query features kept, -1 = the package's). Steps already done (their
# outputs exist) are skipped.
#
# Map side (not timed): the scene; our oracle package of all stills; COLMAP's map = its own SIFT
# (feature_extractor), the TRUE poses, matches of each still with its NEIGHBORS nearest stills
# (matches_importer: SIFT matching + geometric verification) and points from point_triangulator.
# Query side (timed with /usr/bin/time, one thread): COLMAP extracts the queries into the same
# database, matches each against its NEAREST map stills chosen by the TRUE position (it has no
# retrieval without a vocabulary tree: a generous lower bound on its cost), and image_registrator
# registers them; ours runs LocalizeImage (no prior) on each query, on the oracle package as is
# (its index built on the first query) and on the package `tiler build` makes of it (one tile,
# raw rows, the kd-tree stored: what a rover ships, no index build).
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
build="${1:-$root/build}"
out="${2:-/tmp/helimap_registrator_bench}"
side="${SURVEY_SIDE:-96}"
queries="${QUERIES:-24}"
neighbors="${NEIGHBORS:-8}"
nearest="${NEAREST:-10}"
seed="${SEED:-1}"
prep_threads="${PREP_THREADS:-2}"
checks="${CHECKS:-64}"
max_features="${MAX_FEATURES:--1}"
prep="$build/bench/registrator_prepare"
tiler="$build/bin/tiler"
[ -x "$prep" ] || { echo "registrator_prepare not built in $build/bench" >&2; exit 1; }
[ -x "$tiler" ] || { echo "tiler not built in $build/bin" >&2; exit 1; }
command -v colmap >/dev/null || { echo "colmap not found" >&2; exit 1; }
[ -x /usr/bin/time ] || { echo "/usr/bin/time not found (apt-get install time)" >&2; exit 1; }
export QT_QPA_PLATFORM=offscreen
scene="$out/scene"
col="$out/colmap"
times="$out/times"
mkdir -p "$out" "$col" "$times"
log() { echo "[$(date +%T)] $*" >&2; }
# timed NAME CMD...: runs CMD under /usr/bin/time ("%e %U %S %M" = wall s, user s, sys s, peak kB).
timed() {
  local name="$1"
  shift
  /usr/bin/time -f "%e %U %S %M" -o "$times/$name.time" "$@" >"$times/$name.log" 2>&1 ||
    { echo "$name failed, see $times/$name.log" >&2; exit 1; }
  log "$name: $(cat "$times/$name.time") (wall s, user s, sys s, peak kB)"
}

if [ ! -f "$scene/queries/poses.csv" ]; then
  log "simulating the scene (survey side $side m, $queries queries)"
  "$prep" scene --out "$scene" --survey-side "$side" --queries "$queries" --seed "$seed" \
    >"$out/scene.log" 2>&1 || { echo "scene failed, see $out/scene.log" >&2; exit 1; }
fi
map_images=$(($(wc -l <"$scene/aerial/poses.csv") - 1))
log "map: $map_images stills; queries: $queries"

if [ ! -f "$out/map.hmap" ]; then
  log "building the oracle package"
  timed prep_oracle "$prep" oracle --scene "$scene" --out "$out/map.hmap"
fi

# COLMAP's map: its own SIFT on the stills, one PINHOLE camera with the true intrinsics.
params=$(python3 -c 'import json,sys; print(",".join(repr(v) for v in json.load(open(sys.argv[1]))["params"][:4]))' \
  "$scene/aerial/cameras.json")
if [ ! -f "$col/map_extracted" ]; then
  rm -f "$col/database.db"
  log "colmap feature_extractor on the $map_images stills"
  timed prep_map_extract colmap feature_extractor --database_path "$col/database.db" \
    --image_path "$scene/aerial/images" --ImageReader.camera_model PINHOLE \
    --ImageReader.single_camera 1 --ImageReader.camera_params "$params" \
    --SiftExtraction.use_gpu 0 --SiftExtraction.num_threads "$prep_threads"
  touch "$col/map_extracted"
fi
if [ ! -f "$col/map_matched" ]; then
  "$prep" colmap-model --scene "$scene" --database "$col/database.db" --out "$col/true_model" \
    --pairs "$col/map_pairs.txt" --neighbors "$neighbors" >"$col/colmap_model.log" 2>&1
  log "colmap matches_importer on $(wc -l <"$col/map_pairs.txt") map pairs"
  timed prep_map_match colmap matches_importer --database_path "$col/database.db" \
    --match_list_path "$col/map_pairs.txt" --match_type pairs --SiftMatching.use_gpu 0 \
    --SiftMatching.num_threads "$prep_threads"
  touch "$col/map_matched"
fi
if [ ! -f "$col/tri_model/points3D.bin" ]; then
  mkdir -p "$col/tri_model"
  log "colmap point_triangulator (true poses and intrinsics kept fixed)"
  timed prep_triangulate colmap point_triangulator --database_path "$col/database.db" \
    --image_path "$scene/aerial/images" --input_path "$col/true_model" \
    --output_path "$col/tri_model" --Mapper.ba_refine_focal_length 0 \
    --Mapper.ba_refine_principal_point 0 --Mapper.ba_refine_extra_params 0 \
    --Mapper.num_threads "$prep_threads"
fi
colmap model_analyzer --path "$col/tri_model" 2>&1 | grep -E "Registered|Points|Observations|Mean" \
  >"$col/tri_model.txt" || true
log "COLMAP map: $(tr '\n' ';' <"$col/tri_model.txt")"

# --- Timed, one core. ---
export OMP_NUM_THREADS=1
# The fixed cost of image_registrator loading this database and model, with no new image.
if [ ! -f "$col/queries_extracted" ]; then
  mkdir -p "$col/empty_reg"
  log "colmap image_registrator with no query (load overhead)"
  timed register_empty colmap image_registrator --database_path "$col/database.db" \
    --input_path "$col/tri_model" --output_path "$col/empty_reg" --Mapper.num_threads 1
  cp "$col/database.db" "$col/database_map_only.db"
  log "colmap feature_extractor on the $queries queries"
  timed query_extract colmap feature_extractor --database_path "$col/database.db" \
    --image_path "$scene/queries/images" --ImageReader.existing_camera_id 1 \
    --SiftExtraction.use_gpu 0 --SiftExtraction.num_threads 1
  touch "$col/queries_extracted"
fi
"$prep" query-pairs --scene "$scene" --database "$col/database.db" --out "$col/query_pairs.txt" \
  --nearest "$nearest" >"$col/query_pairs.log" 2>&1
if [ ! -f "$col/reg_model/images.bin" ]; then
  log "colmap matches_importer: each query with its $nearest nearest stills"
  timed query_match colmap matches_importer --database_path "$col/database.db" \
    --match_list_path "$col/query_pairs.txt" --match_type pairs --SiftMatching.use_gpu 0 \
    --SiftMatching.num_threads 1
  mkdir -p "$col/reg_model"
  log "colmap image_registrator"
  timed register colmap image_registrator --database_path "$col/database.db" \
    --input_path "$col/tri_model" --output_path "$col/reg_model" --Mapper.num_threads 1
fi
"$prep" score --scene "$scene" --model "$col/reg_model" --out "$out/colmap.csv"
rm -f "$out/table.md"
if [ ! -f "$out/tiled.hmap" ]; then
  log "tiling the oracle package (one tile, raw rows, stored kd-tree)"
  "$tiler" build "$out/map.hmap" --out "$out/tiled.hmap" --tile-size 100000 --compress none \
    >"$out/tiler.log" 2>&1 || { echo "tiler failed, see $out/tiler.log" >&2; exit 1; }
fi
for pkg in map tiled; do
  log "our localizer on the queries, $pkg.hmap (one thread, checks $checks)"
  "$prep" localize --scene "$scene" --map "$out/$pkg.hmap" --out "$out/ours_$pkg.csv" \
    --checks "$checks" --max-features "$max_features" >"$out/localize_$pkg.log" 2>&1 ||
    { echo "localize failed, see $out/localize_$pkg.log" >&2; exit 1; }
  echo "## ours on $pkg.hmap" | tee -a "$out/table.md"
  "$prep" table --ours "$out/ours_$pkg.csv" --colmap "$out/colmap.csv" --times "$times" \
    --map-images "$map_images" | tee -a "$out/table.md"
done
