// The `track` command: `localizer track` / `geomatch track`.
//
//   track --map-image MAP.tif|png (--video FLIGHT.mp4 | --images DIR) --out path.geojson
//         [--csv path.csv] [--png path.png] [--georef MAP.json] [--scene scene.json |
//         --geo-origin lat,lon[,alt]] [--detector surf|sift] [--hessian 6000] [--no-equalize]
//         [--filter min_distance|ratio] [--k 2] [--ratio 0.8] [--ransac-threshold 3]
//         [--min-inliers 8] [--smooth N] [--step N] [--max-frames N]
//
// Localizes every frame on the map image (geomatch/tracking.h) and writes the path as GeoJSON
// (--out), CSV (default: --out with .csv) and a PNG drawing (default: --out with .png). The map
// image's geo-reference is read from --georef or found beside it (MAP.json); the geo origin from
// --geo-origin, from --scene (a simulator scene.json) or from the geo-reference JSON.
#pragma once

namespace helimap::geomatch {

// Runs the command. argv[0] is the command name ("track"); options start at argv[1]. Prints a
// one-line summary to stdout and errors as one line to stderr; returns the process exit code
// (0 success, 2 bad arguments, 1 other failures). Never throws.
int RunTrackCommand(int argc, const char* const* argv);

}  // namespace helimap::geomatch
