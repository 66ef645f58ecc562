#!/usr/bin/env bash
# Side-by-side benchmark on ../shared/datasets/caliterra: our `mapbuilder build` against stock
# COLMAP (feature_extractor + spatial_matcher + mapper, CPU) on the same images. Prints one table:
# wall time, CPU time, peak memory (max RSS over the stage's processes), registered images, mean
# reprojection error, GPS residuals and the ratio. The GPS row fits both models the same way
# (gps_residuals.py: least-squares similarity to the EXIF GPS in ENU), so it compares the
# reconstructions; our own robust, levelled geo-registration is a row of its own. Run by hand (about 20-25
# minutes on 2 cores):
#   bench/mapbuilder/bench_caliterra.sh [BUILD_DIR] [OUT_DIR]
# PHASES="colmap ours table" (default) selects what runs; a phase not run reuses OUT_DIR's results
# of an earlier run (e.g. PHASES="ours table" after changing our pipeline only).
# Numbers are only meaningful on an otherwise idle machine.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
build="${1:-$root/build}"
out="${2:-/tmp/helimap_bench_mapbuilder}"
images="$root/../shared/datasets/caliterra/images"
[ -d "$images" ] || { echo "caliterra not found at $images" >&2; exit 1; }
threads="${THREADS:-2}"
phases="${PHASES:-colmap ours table}"
mkdir -p "$out"
export QT_QPA_PLATFORM=offscreen
py=/usr/bin/python3

# Runs a command under /usr/bin/time; writes "wall_s max_rss_kb user_s sys_s" to LOG.time.
timed() {
  local log="$1"; shift
  /usr/bin/time -f "%e %M %U %S" -o "$log.time" "$@" >"$log" 2>&1
}

if [[ " $phases " == *" colmap "* ]]; then
  rm -rf "$out/colmap" && mkdir -p "$out/colmap/sparse"
  db="$out/colmap/database.db"
  timed "$out/colmap_fe.log" colmap feature_extractor --database_path "$db" \
    --image_path "$images" --ImageReader.single_camera 1 --SiftExtraction.use_gpu 0 \
    --SiftExtraction.num_threads "$threads"
  timed "$out/colmap_sm.log" colmap spatial_matcher --database_path "$db" \
    --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$threads"
  timed "$out/colmap_mp.log" colmap mapper --database_path "$db" \
    --image_path "$images" --output_path "$out/colmap/sparse" --Mapper.num_threads "$threads"
  largest=$(for d in "$out"/colmap/sparse/*/; do
    n=$(colmap model_analyzer --path "$d" 2>&1 | sed -n 's/.*Registered images: *\([0-9]*\).*/\1/p')
    echo "$n $d"; done | sort -n | tail -1)
  echo "${largest#* }" >"$out/colmap/largest"
  # Reference geo-registration: the EXIF GPS (stored by feature_extractor in images.prior_t*).
  mkdir -p "$out/colmap/aligned"
  colmap model_aligner --input_path "${largest#* }" --output_path "$out/colmap/aligned" \
    --database_path "$db" --ref_is_gps 1 --alignment_type enu --robust_alignment 1 \
    --robust_alignment_max_error 10 >"$out/colmap_align.log" 2>&1 || true
fi

if [[ " $phases " == *" ours "* ]]; then
  rm -rf "$out/ours"
  timed "$out/ours.log" "$build/bin/mapbuilder" build --images "$images" \
    --out "$out/ours/caliterra.hmap" --work "$out/ours/work" --threads "$threads" --force
fi

[[ " $phases " == *" table "* ]] || exit 0
read -r our_s our_kb our_u our_sy <"$out/ours.log.time"
read -r fe_s fe_kb fe_u fe_sy <"$out/colmap_fe.log.time"
read -r sm_s sm_kb sm_u sm_sy <"$out/colmap_sm.log.time"
read -r mp_s mp_kb mp_u mp_sy <"$out/colmap_mp.log.time"
cpu() { $py -c "import sys;v=[float(x) for x in sys.argv[1:] if x];print('%.1f'%sum(v) if len(v)==len(sys.argv)-1 else '-')" "$@"; }
our_cpu=$(cpu "${our_u:-}" "${our_sy:-}")
col_cpu=$(cpu "${fe_u:-}" "${fe_sy:-}" "${sm_u:-}" "${sm_sy:-}" "${mp_u:-}" "${mp_sy:-}")
report="$out/ours/work/report.json"
our_reg=$($py -c "import json;print(json.load(open('$report'))['images_registered'])")
our_err=$($py -c "import json;print('%.3f'%json.load(open('$report'))['mean_reprojection_error_px'])")
our_gps=$($py -c "import json;g=json.load(open('$report'))['georef'];print('%.1f / %.1f'%(g.get('rms_horizontal_m',-1),g.get('rms_vertical_m',-1)))")
largest=$(cat "$out/colmap/largest")
analysis=$(colmap model_analyzer --path "$largest" 2>&1)
col_reg=$(sed -n 's/.*Registered images: *\([0-9]*\).*/\1/p' <<<"$analysis")
col_err=$(sed -n 's/.*Mean reprojection error: *\([0-9.]*\).*/\1/p' <<<"$analysis")
# Both models against the GPS with the same least-squares similarity: horizontal / vertical RMS.
col_gps=$($py "$root/bench/mapbuilder/gps_residuals.py" "$largest" "$out/colmap/database.db" 2>/dev/null || echo "-")
our_ls_gps=$($py "$root/bench/mapbuilder/gps_residuals.py" "$out/ours/work/model_georef" "$out/ours/work/database.db" 2>/dev/null || echo "-")
col_aligner=$(sed -n 's/.*Alignment error: *\([0-9.]*\) (mean), *\([0-9.]*\) (median).*/\1 \/ \2/p' "$out/colmap_align.log" 2>/dev/null)
col_s=$($py -c "print('%.1f'%($fe_s+$sm_s+$mp_s))")
col_kb=$(printf "%s\n%s\n%s\n" "$fe_kb" "$sm_kb" "$mp_kb" | sort -n | tail -1)

printf "\n%-34s %12s %12s %10s\n" "caliterra (75 images)" "mapbuilder" "COLMAP" "ratio"
printf "%-34s %12.1f %12.1f %10.2f\n" "wall time [s]" "$our_s" "$col_s" "$($py -c "print($our_s/$col_s)")"
printf "%-34s %12d %12d %10.2f\n" "peak memory [MB]" "$((our_kb/1024))" "$((col_kb/1024))" "$($py -c "print($our_kb/$col_kb)")"
printf "%-34s %12s %12s\n" "registered images" "$our_reg" "$col_reg"
printf "%-34s %12s %12s\n" "mean reprojection error [px]" "$our_err" "$col_err"
if [[ "$our_cpu" != "-" && "$col_cpu" != "-" ]]; then
  printf "%-34s %12s %12s %10.2f\n" "CPU time user+sys [s]" "$our_cpu" "$col_cpu" "$($py -c "print($our_cpu/$col_cpu)")"
fi
printf "%-34s %12s %12s\n" "GPS RMS H / V, same LS fit [m]" "$our_ls_gps" "$col_gps"
printf "%-34s %12s %12s\n" "GPS RMS H / V, own georef [m]" "$our_gps" "-"
printf "%-34s %12s %12s\n" "model_aligner mean / median [m]" "-" "${col_aligner:--}"
printf "%-34s %12s %12s\n" "COLMAP stages fe+match+map [s]" "" "$fe_s+$sm_s+$mp_s"
$py -c "import json;t=json.load(open('$report'))['timings_s'];print('mapbuilder stages [s]: '+', '.join('%s %.1f'%(k,v['seconds']) for k,v in t.items()))"
