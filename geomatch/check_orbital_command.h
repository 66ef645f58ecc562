// The `check-orbital` command: `mapbuilder check-orbital` / `geomatch check-orbital`.
//
//   check-orbital PKG --orbital ORBITAL.tif|png [--georef ORBITAL.json] [--roi W,H]
//                 [--threshold 0.5] [--tolerance 2] [--detector sift|surf] [--no-refine]
//                 [--out CORRECTED.hmap] [--report REPORT.json]
//
// Compares the package with the orbital image region by region (geomatch/orbital_check.h),
// prints one line per region (score before/after, status, correction) and the verdict to stdout,
// writes the corrected package atomically to --out and the JSON report (ReportToJson) to
// --report when given.
#pragma once

namespace helimap::geomatch {

// Runs the command. argv[0] is the command name ("check-orbital"); arguments start at argv[1].
// Returns the exit code: 0 when the map passed (every scored region passes on the map as
// written), kCheckOrbitalUnverified when it was checked (and written) but did not pass, 2 for bad
// arguments, 1 for other failures. Never throws.
int RunCheckOrbitalCommand(int argc, const char* const* argv);

// Exit code of a completed check whose map did not pass (some region unverified, or none scored).
inline constexpr int kCheckOrbitalUnverified = 3;

}  // namespace helimap::geomatch
