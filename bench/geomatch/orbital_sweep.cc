// The orbital check on a simulated map (small preset), undrifted and with a drift injected into
// the map segment north of a split line: prints both per-region reports and the share of the
// drift removed (mean landmark displacement of the segment from the truth, before and after).
//   orbital_sweep [--seed 1] [--orbital-gsd 0.05] [--rot-deg 3] [--shift-m 1] [--scale 1.02]
//                 [--roi 3] [--view ortho|landmarks] [--tolerance 2] [--detector sift|surf]
#include <cmath>
#include <cstdio>
#include <iostream>

#include "base/cli.h"
#include "base/logging.h"
#include "geomatch/orbital_check.h"
#include "tests/geomatch/sim_map.h"

namespace helimap::geomatch {
namespace {

int Run(int argc, const char* const* argv) {
  ArgParser args("orbital_sweep", "Runs the orbital check on a simulated map with drift.");
  args.AddOption("seed", "scene seed", "1");
  args.AddOption("orbital-gsd", "orbital ground sample distance, m/px", "0.05");
  args.AddOption("rot-deg", "injected rotation, degrees", "3");
  args.AddOption("shift-m", "injected shift (east), metres", "1");
  args.AddOption("scale", "injected scale", "1.02");
  args.AddOption("roi", "region size, metres", "3");
  args.AddOption("view", "map top-down view: ortho|landmarks", "ortho");
  args.AddOption("tolerance", "edge tolerance, orbital px", "2");
  args.AddOption("threshold", "pass threshold", "0.2");
  args.AddOption("score-features", "features per set in the MST score", "100");
  args.AddOption("detector", "sift|surf", "sift");
  if (Status s = args.Parse(argc, argv); !s.ok()) return ExitWithError("orbital_sweep", s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  SetMinLogLevel(LogLevel::kWarning);
  const double rot = *args.GetDouble("rot-deg"), shift = *args.GetDouble("shift-m");
  const double scale = *args.GetDouble("scale"), roi = *args.GetDouble("roi");
  // Landmarks over [0.5, 6.5]^2 of the 8 m patch; the segment north of y = 3.5 (the second row
  // of 3 m regions) drifts about its south-west corner and stays inside the orbital image.
  auto m = testing::MakeSimMap(static_cast<uint64_t>(*args.GetInt("seed")),
                               *args.GetDouble("orbital-gsd"), 0.04, 0.5, 0.5, 6.5, 6.5);
  if (!m.ok()) return ExitWithError("orbital_sweep", m.status());
  OrbitalCheckOptions o;
  o.roi_width_m = o.roi_height_m = roi;
  o.edge_tolerance_px = *args.GetDouble("tolerance");
  o.pass_threshold = *args.GetDouble("threshold");
  o.score_features = static_cast<int>(*args.GetInt("score-features"));
  o.detector =
      args.Get("detector") == "surf" ? features::FeatureType::kSurf : features::FeatureType::kSift;
  const bool use_ortho = args.Get("view") == "ortho";
  {
    featuredb::MapPackage p = m->package;
    auto r =
        CheckOrbital(&p, m->flight.orbital, m->flight.georef, o, use_ortho ? &m->ortho : nullptr);
    if (!r.ok()) return ExitWithError("orbital_sweep", r.status());
    std::printf("undrifted map:\n%s\n", FormatReport(*r).c_str());
  }
  const featuredb::MapPackage truth = m->package;
  const testing::SegmentDrift drift = testing::MakeSegmentDrift(0.5, 3.5, rot, scale, shift, 0.0);
  const std::vector<int> drifted = testing::InjectSegmentDrift(drift, &*m);
  featuredb::MapPackage p = m->package;
  auto mean_error = [&](const featuredb::MapPackage& q) {
    double e = 0;
    for (int i : drifted) {
      e += std::hypot(q.landmarks[i].position[0] - truth.landmarks[i].position[0],
                      q.landmarks[i].position[1] - truth.landmarks[i].position[1]);
    }
    return e / std::max<size_t>(1, drifted.size());
  };
  const double before = mean_error(p);
  auto r =
      CheckOrbital(&p, m->flight.orbital, m->flight.georef, o, use_ortho ? &m->ortho : nullptr);
  if (!r.ok()) return ExitWithError("orbital_sweep", r.status());
  const double after = mean_error(p);
  std::printf("drift %.1f deg, %.2f m, scale %.3f north of y = 3.5 m:\n%s", rot, shift, scale,
              FormatReport(*r).c_str());
  std::printf("mean landmark drift of the segment: %.3f m -> %.3f m (%.1f%% removed)\n", before,
              after, 100.0 * (1.0 - after / before));
  return 0;
}

}  // namespace
}  // namespace helimap::geomatch

int main(int argc, char** argv) {
  return helimap::RunCli("orbital_sweep", [&]() { return helimap::geomatch::Run(argc, argv); });
}
