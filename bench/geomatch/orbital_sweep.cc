// The orbital check on a simulated map, undrifted and with drift injected into one region:
// prints the per-region report and the drift removed (share of the mean landmark displacement).
//   orbital_sweep [--seed N] [--rot-deg 3] [--shift-m 1] [--scale 1.02] [--roi 2.5]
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
  args.AddOption("rot-deg", "injected rotation, degrees", "3");
  args.AddOption("shift-m", "injected shift (east), metres", "1");
  args.AddOption("scale", "injected scale", "1.02");
  args.AddOption("roi", "region size, metres", "2.5");
  args.AddOption("region", "position in the visiting order of the drifted region", "1");
  if (Status s = args.Parse(argc, argv); !s.ok()) return ExitWithError("orbital_sweep", s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  SetMinLogLevel(LogLevel::kWarning);
  const double rot = *args.GetDouble("rot-deg"), shift = *args.GetDouble("shift-m");
  const double scale = *args.GetDouble("scale"), roi = *args.GetDouble("roi");
  const int region = static_cast<int>(*args.GetInt("region"));
  auto m = testing::MakeSimMap(static_cast<uint64_t>(*args.GetInt("seed")), 0.03, 0.04, 1.5, 1.5,
                               6.5, 6.5);
  if (!m.ok()) return ExitWithError("orbital_sweep", m.status());
  OrbitalCheckOptions o;
  o.roi_width_m = o.roi_height_m = roi;
  {
    featuredb::MapPackage p = m->package;
    auto r = CheckOrbital(&p, m->flight.orbital, m->flight.georef, o);
    if (!r.ok()) return ExitWithError("orbital_sweep", r.status());
    std::printf("undrifted map:\n%s\n", FormatReport(*r).c_str());
  }
  featuredb::MapPackage p = m->package;
  auto plan = PlanRegions(p, o);
  if (!plan.ok() || region >= static_cast<int>(plan->order.size())) {
    std::fprintf(stderr, "bad region\n");
    return 1;
  }
  const int cell = plan->order[region];
  Eigen::Vector2d c(0, 0);
  for (int i : plan->landmarks[cell]) {
    c += Eigen::Vector2d(p.landmarks[i].position[0], p.landmarks[i].position[1]);
  }
  c /= plan->landmarks[cell].size();
  Similarity2d d;
  d.scale = scale;
  d.angle_rad = rot * M_PI / 180.0;
  d.t = c - scale * (d.Rotation() * c) + Eigen::Vector2d(shift, 0.0);
  ApplyCorrection(d, 0.0, plan->images[cell], plan->landmarks[cell], &p);
  auto mean_error = [&](const featuredb::MapPackage& q) {
    double e = 0;
    for (int i : plan->landmarks[cell]) {
      e += std::hypot(q.landmarks[i].position[0] - m->package.landmarks[i].position[0],
                      q.landmarks[i].position[1] - m->package.landmarks[i].position[1]);
    }
    return e / plan->landmarks[cell].size();
  };
  const double before = mean_error(p);
  auto r = CheckOrbital(&p, m->flight.orbital, m->flight.georef, o);
  if (!r.ok()) return ExitWithError("orbital_sweep", r.status());
  const double after = mean_error(p);
  std::printf("drift %.1f deg, %.2f m, scale %.3f in region %d:\n%s", rot, shift, scale, region,
              FormatReport(*r).c_str());
  std::printf("mean landmark drift of the region: %.3f m -> %.3f m (%.1f%% removed)\n", before,
              after, 100.0 * (1.0 - after / before));
  return 0;
}

}  // namespace
}  // namespace helimap::geomatch

int main(int argc, char** argv) {
  return helimap::RunCli("orbital_sweep", [&]() { return helimap::geomatch::Run(argc, argv); });
}
