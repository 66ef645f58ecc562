#!/usr/bin/env bash
# Installs the Debian 12 packages this project builds and runs with.
# Non-interactive, idempotent and quiet: packages already present are skipped, and
# `apt-get update` runs at most once, only when something is missing.
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config git
  colmap                    # structure from motion, driven as a subprocess
  libopencv-dev             # image processing, FLANN, RANSAC, PnP
  libceres-dev              # robust non-linear least squares (geo-registration, ICP)
  libgeographiclib-dev      # geodetic <-> ENU on WGS84 and the Mars ellipsoid
  libopenimageio-dev        # image input with EXIF, tiled mip-mapped TIFF output
  openimageio-tools         # OpenImageIO's CMake config references its tools (iconvert, ...)
  libgtest-dev libgmock-dev # unit tests
  libsqlite3-dev            # COLMAP's database.db
  libeigen3-dev             # geometry
  libxxhash-dev             # XXH3 section checksums of the map package
  nlohmann-json3-dev        # JSON for reports, ground truth, --json output
  ffmpeg                    # video encode/decode for the simulated flight video
  libgeotiff-dev libtiff-dev  # GeoTIFF orthomosaics (7 packages; GDAL would pull 70)
  clang libclang-rt-14-dev  # libFuzzer and sanitizer runtimes for the fuzz targets
  clang-format clang-tidy
  python3 python3-numpy     # by-hand benchmark scripts (bench/mapbuilder/gps_residuals.py)
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install_deps: all ${#packages[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install_deps: installing ${#missing[@]} packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "install_deps: done"
