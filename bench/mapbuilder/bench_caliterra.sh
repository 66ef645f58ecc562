#!/usr/bin/env bash
# Side-by-side benchmark on ../shared/datasets/caliterra: our `mapbuilder build` against stock
# COLMAP (feature_extractor + spatial_matcher + mapper, CPU) on the same images. Prints one table:
# wall time, peak memory (max RSS over the stage's processes), registered images, mean
# reprojection error, and the ratio. Run by hand (about 20-25 minutes on 2 cores):
#   bench/mapbuilder/bench_caliterra.sh [BUILD_DIR] [OUT_DIR]
# Numbers are only meaningful on an otherwise idle machine.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
build="${1:-$root/build}"
out="${2:-/tmp/helimap_bench_mapbuilder}"
images="$root/../shared/datasets/caliterra/images"
[ -d "$images" ] || { echo "caliterra not found at $images" >&2; exit 1; }
threads="${THREADS:-2}"
rm -rf "$out" && mkdir -p "$out"
export QT_QPA_PLATFORM=offscreen

# Runs a command under /usr/bin/time; prints "seconds max_rss_kb".
timed() {
  local log="$1"; shift
  /usr/bin/time -f "%e %M" -o "$log.time" "$@" >"$log" 2>&1
  cat "$log.time"
}

# --- ours
read -r our_s our_kb < <(timed "$out/ours.log" "$build/bin/mapbuilder" build --images "$images" \
  --out "$out/ours/caliterra.hmap" --work "$out/ours/work" --threads "$threads" --force)
our_reg=$(python3 -c "import json;print(json.load(open('$out/ours/work/report.json'))['images_registered'])")
our_err=$(python3 -c "import json;print('%.3f'%json.load(open('$out/ours/work/report.json'))['mean_reprojection_error_px'])")
our_gps=$(python3 -c "import json;g=json.load(open('$out/ours/work/report.json'))['georef'];print('%.2f'%g.get('rms_all_m',-1))")

# --- stock COLMAP
mkdir -p "$out/colmap/sparse"
db="$out/colmap/database.db"
read -r fe_s fe_kb < <(timed "$out/colmap_fe.log" colmap feature_extractor --database_path "$db" \
  --image_path "$images" --ImageReader.single_camera 1 --SiftExtraction.use_gpu 0 \
  --SiftExtraction.num_threads "$threads")
read -r sm_s sm_kb < <(timed "$out/colmap_sm.log" colmap spatial_matcher --database_path "$db" \
  --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$threads")
read -r mp_s mp_kb < <(timed "$out/colmap_mp.log" colmap mapper --database_path "$db" \
  --image_path "$images" --output_path "$out/colmap/sparse" --Mapper.num_threads "$threads")
largest=$(for d in "$out"/colmap/sparse/*/; do
  n=$(colmap model_analyzer --path "$d" 2>&1 | sed -n 's/.*Registered images: *\([0-9]*\).*/\1/p')
  echo "$n $d"; done | sort -n | tail -1)
col_reg=${largest%% *}
col_err=$(colmap model_analyzer --path "${largest#* }" 2>&1 | sed -n 's/.*Mean reprojection error: *\([0-9.]*\).*/\1/p')
col_s=$(python3 -c "print('%.1f'%($fe_s+$sm_s+$mp_s))")
col_kb=$(printf "%s\n%s\n%s\n" "$fe_kb" "$sm_kb" "$mp_kb" | sort -n | tail -1)

printf "\n%-28s %12s %12s %10s\n" "caliterra (75 images)" "mapbuilder" "COLMAP" "ratio"
printf "%-28s %12.1f %12.1f %10.2f\n" "wall time [s]" "$our_s" "$col_s" "$(python3 -c "print($our_s/$col_s)")"
printf "%-28s %12d %12d %10.2f\n" "peak memory [MB]" "$((our_kb/1024))" "$((col_kb/1024))" "$(python3 -c "print($our_kb/$col_kb)")"
printf "%-28s %12s %12s\n" "registered images" "$our_reg" "$col_reg"
printf "%-28s %12s %12s\n" "mean reprojection error [px]" "$our_err" "$col_err"
printf "%-28s %12s %12s\n" "GPS residual RMS [m]" "$our_gps" "-"
printf "%-28s %12s %12s\n" "COLMAP stages [s]" "" "$fe_s+$sm_s+$mp_s"
python3 -c "import json;t=json.load(open('$out/ours/work/report.json'))['timings_s'];print('mapbuilder stages [s]: '+', '.join('%s %.1f'%(k,v['seconds']) for k,v in t.items()))"
