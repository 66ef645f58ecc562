#!/usr/bin/env bash
# Robustness matrix of issue 13: our `mapbuilder build` (CLI defaults) and stock COLMAP 3.8
# (feature_extractor + spatial_matcher with GPS / exhaustive_matcher without + mapper, CPU) on the
# same inputs in one run. Prints per input: registered images (of offered), models, mean
# reprojection error, GPS RMS horizontal / vertical of the same least-squares fit
# (gps_residuals.py), wall time, peak memory, and the ratio of the wall times.
#   bench/mapbuilder/robustness_matrix.sh [BUILD_DIR] [OUT_DIR]
# INPUTS selects rows (default: all); SIDES="ours colmap" selects what runs (a side not run reuses
# OUT_DIR's earlier results). Inputs:
#   caliterra, caliterra_every2, caliterra_every3, caliterra_grey, caliterra_half, toledo, copr:
#     the real surveys of ../shared/datasets (degraded copies by bench/degrade_images, EXIF kept);
#   sim_poor60, sim_gap, sim_blur, sim_exposure, sim_oblique: simulator surveys made hard on
#     purpose (see SIM_ARGS below; stills only, GPS from the simulator's gps.csv for ours, none
#     for COLMAP, which reads GPS from EXIF only and so matches these exhaustively).
# Numbers are only meaningful on an otherwise idle machine (about 2-3 hours for everything).
set -uo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
build="${1:-$root/build}"
out="${2:-/tmp/helimap_robustness}"
data="$root/../shared/datasets"
threads="${THREADS:-2}"
sides="${SIDES:-ours colmap}"
all="caliterra caliterra_every2 caliterra_every3 caliterra_grey caliterra_half toledo copr"
all="$all sim_poor60 sim_gap sim_blur sim_exposure sim_oblique"
inputs="${INPUTS:-$all}"
export QT_QPA_PLATFORM=offscreen
py=/usr/bin/python3
mkdir -p "$out"

declare -A SIM_ARGS=(
  [sim_poor60]="--terrain poor --forward-overlap 0.6 --seed 11"
  [sim_gap]="--altitude 2 --gap-lines 2,3 --seed 12"
  [sim_blur]="--motion-blur 4 --seed 13"
  [sim_exposure]="--exposure-jitter 0.3 --seed 14"
  [sim_oblique]="--oblique-leg 15 --seed 15"
)

# Runs a command under /usr/bin/time; writes "wall_s max_rss_kb" to LOG.time.
timed() {
  local log="$1"; shift
  /usr/bin/time -f "%e %M" -o "$log.time" "$@" >"$log" 2>&1
}

# The image folder of an input (prepared once).
images_of() {
  local name="$1" dir="$out/inputs/$1"
  case "$name" in
    caliterra) echo "$data/caliterra/images" ;;
    toledo) echo "$data/toledo/images" ;;
    copr) echo "$data/copr/images" ;;
    caliterra_every2 | caliterra_every3 | caliterra_grey | caliterra_half)
      if [ ! -d "$dir" ]; then
        case "$name" in
          caliterra_every2) a="--every 2" ;;
          caliterra_every3) a="--every 3" ;;
          caliterra_grey) a="--grey" ;;
          caliterra_half) a="--scale 0.5" ;;
        esac
        "$build/bench/degrade_images" --in "$data/caliterra/images" --out "$dir" $a >/dev/null
      fi
      echo "$dir" ;;
    sim_*)
      if [ ! -d "$dir/aerial/images" ]; then
        "$build/bin/simulate" scene --preset small --out "$dir" --no-video ${SIM_ARGS[$name]} \
          >"$out/$name.simulate.log" 2>&1
      fi
      echo "$dir/aerial/images" ;;
  esac
}

has_gps() { [[ "$1" != copr && "$1" != sim_* ]]; }

run_ours() {
  local name="$1" images="$2" o="$out/$1/ours"
  rm -rf "$o" && mkdir -p "$o"
  timed "$o/build.log" "$build/bin/mapbuilder" build --images "$images" --out "$o/map.hmap" \
    --work "$o/work" --threads "$threads" --min-registered 0
}

run_colmap() {
  local name="$1" images="$2" o="$out/$1/colmap"
  rm -rf "$o" && mkdir -p "$o/sparse"
  local matcher=exhaustive_matcher
  has_gps "$name" && matcher=spatial_matcher
  timed "$o/fe.log" colmap feature_extractor --database_path "$o/database.db" \
    --image_path "$images" --SiftExtraction.use_gpu 0 --SiftExtraction.num_threads "$threads"
  timed "$o/match.log" colmap "$matcher" --database_path "$o/database.db" \
    --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$threads"
  timed "$o/mapper.log" colmap mapper --database_path "$o/database.db" --image_path "$images" \
    --output_path "$o/sparse" --Mapper.num_threads "$threads"
}

# "registered models error_px" of a COLMAP model folder set (largest model first).
colmap_figures() {
  local sparse="$1" best="" n=0 models=0
  for d in "$sparse"/*/; do
    [ -f "$d/images.bin" ] || continue
    models=$((models + 1))
    local k
    k=$(colmap model_analyzer --path "$d" 2>&1 | sed -n 's/.*Registered images: *\([0-9]*\).*/\1/p')
    if [ "${k:-0}" -gt "$n" ]; then n=$k; best=$d; fi
  done
  local err="-"
  [ -n "$best" ] && err=$(colmap model_analyzer --path "$best" 2>&1 |
    sed -n 's/.*Mean reprojection error: *\([0-9.]*\).*/\1/p')
  echo "$n $models $err $best"
}

for name in $inputs; do
  images=$(images_of "$name")
  [[ " $sides " == *" ours "* ]] && run_ours "$name" "$images"
  [[ " $sides " == *" colmap "* ]] && run_colmap "$name" "$images"
done

printf "\n%-18s %9s | %-22s | %-22s | %-15s | %7s %7s %6s | %6s %6s\n" "input" "offered" \
  "ours: reg models px" "COLMAP: reg models px" "GPS H/V ours|col" "ours s" "col s" "ratio" \
  "MB us" "MB col"
for name in $inputs; do
  images=$(images_of "$name")
  offered=$(ls "$images" | wc -l)
  o="$out/$name/ours"
  c="$out/$name/colmap"
  ours="-"; col="-"; our_s="-"; col_s="-"; ratio="-"; our_mb="-"; col_mb="-"; gps="-"
  if [ -f "$o/work/report.json" ]; then
    ours=$($py -c "import json;r=json.load(open('$o/work/report.json'));print('%d %d->1 %.2f'%(r['images_registered'],r['models'],r['mean_reprojection_error_px']))")
    read -r our_s our_kb <"$o/build.log.time"
    our_mb=$((our_kb / 1024))
  fi
  if [ -f "$c/mapper.log.time" ]; then
    read -r n models err best <<<"$(colmap_figures "$c/sparse")"
    col="$n $models $err"
    col_s=$($py -c "import sys;print('%.0f'%sum(float(open(f).read().split()[0]) for f in sys.argv[1:]))" \
      "$c/fe.log.time" "$c/match.log.time" "$c/mapper.log.time")
    col_mb=$(($(cat "$c"/*.time | awk '{print $2}' | sort -n | tail -1) / 1024))
    [ "$our_s" != "-" ] && ratio=$($py -c "print('%.2f'%($our_s/$col_s))")
  fi
  if has_gps "$name"; then
    g1=$($py "$root/bench/mapbuilder/gps_residuals.py" "$o/work/model_georef" "$o/work/database.db" 2>/dev/null || echo "-")
    g2="-"
    [ -n "${best:-}" ] && g2=$($py "$root/bench/mapbuilder/gps_residuals.py" "$best" "$c/database.db" 2>/dev/null || echo "-")
    gps="$g1|$g2"
  fi
  printf "%-18s %9s | %-22s | %-22s | %-15s | %7s %7s %6s | %6s %6s\n" "$name" "$offered" \
    "$ours" "$col" "$gps" "$our_s" "$col_s" "$ratio" "$our_mb" "$col_mb"
done
