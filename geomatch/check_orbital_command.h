// The `check-orbital` command: `mapbuilder check-orbital` / `geomatch check-orbital`.
//
//   check-orbital PKG --orbital ORBITAL.tif|png [--georef ORBITAL.json] [--roi W,H]
//                 [--threshold 0.5] [--tolerance 2] [--detector sift|surf] [--no-refine]
//                 [--out CORRECTED.hmap]
//
// Compares the package with the orbital image region by region (geomatch/orbital_check.h),
// prints one line per region (score before/after, refined, correction) to stdout, and writes the
// corrected package atomically to --out when given.
#pragma once

namespace helimap::geomatch {

// Runs the command. argv[0] is the command name ("check-orbital"); arguments start at argv[1].
// Returns the exit code (0 success, 2 bad arguments, 1 other failures). Never throws.
int RunCheckOrbitalCommand(int argc, const char* const* argv);

}  // namespace helimap::geomatch
