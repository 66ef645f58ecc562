// The orbital check over several scene seeds and orbital resolutions (issue 8's figures): for
// each (seed, GSD) the undrifted map's region scores (all should pass unrefined) and, with a drift
// injected into the map segment north of y = 3.5 m, the fully drifted regions' scores before and
// after, and the share of the segment's drift removed over every landmark and every camera
// centre of the segment (measured against the truth).
//   orbital_seeds [--seeds 1,2,3] [--gsds 0.05,0.08] [--rot-deg 3] [--shift-m 1] [--scale 1.02]
//                 [--draws 9] [--no-propagate]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <set>

#include "base/cli.h"
#include "base/logging.h"
#include "geomatch/orbital_check.h"
#include "tests/geomatch/sim_map.h"

namespace helimap::geomatch {
namespace {

int Run(int argc, const char* const* argv) {
  ArgParser args("orbital_seeds", "Orbital check figures over seeds and orbital resolutions.");
  args.AddOption("seeds", "scene seeds", "1,2,3");
  args.AddOption("gsds", "orbital ground sample distances, m/px", "0.05,0.08");
  args.AddOption("rot-deg", "injected rotation, degrees", "3");
  args.AddOption("shift-m", "injected shift (east), metres", "1");
  args.AddOption("scale", "injected scale", "1.02");
  args.AddOption("draws", "median score draws (1 = single MST score)", "9");
  args.AddFlag("no-propagate", "do not extend verified corrections (step 5)");
  if (Status s = args.Parse(argc, argv); !s.ok()) return ExitWithError("orbital_seeds", s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  SetMinLogLevel(LogLevel::kWarning);
  auto seeds = args.GetDoubles("seeds");
  auto gsds = args.GetDoubles("gsds");
  if (!seeds.ok()) return ExitWithError("orbital_seeds", seeds.status());
  if (!gsds.ok()) return ExitWithError("orbital_seeds", gsds.status());
  OrbitalCheckOptions o;
  o.roi_width_m = o.roi_height_m = 3.0;
  o.score_draws = static_cast<int>(*args.GetInt("draws"));
  o.propagate = !args.Flag("no-propagate");
  std::printf(
      "seed  gsd   | undrifted: min   max   refined | drifted full: before(max) after(min) | "
      "segment drift removed: landmarks  cameras | propagated\n");
  for (double seed : *seeds) {
    for (double gsd : *gsds) {
      auto m = testing::MakeSimMap(static_cast<uint64_t>(seed), gsd, 0.04, 0.5, 0.5, 6.5, 6.5);
      if (!m.ok()) return ExitWithError("orbital_seeds", m.status());
      featuredb::MapPackage clean = m->package;
      auto rc = CheckOrbital(&clean, m->flight.orbital, m->flight.georef, o, &m->ortho);
      if (!rc.ok()) return ExitWithError("orbital_seeds", rc.status());
      double umin = 1, umax = 0;
      for (const RegionReport& r : rc->regions) {
        if (!r.scored) continue;
        umin = std::min(umin, r.score_before);
        umax = std::max(umax, r.score_before);
      }
      const featuredb::MapPackage truth = m->package;
      const testing::SegmentDrift drift =
          testing::MakeSegmentDrift(0.5, 3.5, *args.GetDouble("rot-deg"), *args.GetDouble("scale"),
                                    *args.GetDouble("shift-m"), 0.0);
      const std::vector<int> lms = testing::InjectSegmentDrift(drift, &*m);
      std::vector<int> imgs;
      for (size_t i = 0; i < truth.images.size(); ++i) {
        if (testing::ImageCentreXy(truth.images[i]).y() >= drift.y_split_m)
          imgs.push_back(static_cast<int>(i));
      }
      featuredb::MapPackage p = m->package;
      auto plan = PlanRegions(p, o);
      auto rd = CheckOrbital(&p, m->flight.orbital, m->flight.georef, o, &m->ortho);
      if (!rd.ok() || !plan.ok()) return ExitWithError("orbital_seeds", rd.status());
      const std::set<int> drifted(lms.begin(), lms.end());
      double dbefore = 0, dafter = 1;
      for (const RegionReport& r : rd->regions) {
        const int cell = r.row * plan->cols + r.col;
        int n = 0;
        for (int i : plan->landmarks[cell]) n += drifted.count(i) ? 1 : 0;
        if (n != static_cast<int>(plan->landmarks[cell].size()) || n < 3000 || !r.scored) continue;
        dbefore = std::max(dbefore, r.score_before);
        dafter = std::min(dafter, r.score_after);
      }
      const testing::DriftRemoval removed =
          testing::MeasureDriftRemoval(truth, m->package, p, lms, imgs);
      std::printf(
          "%4.0f  %.3f |            %.3f %.3f %7d |              %.3f       %.3f      |"
          "                         %5.1f %%   %5.1f %% | %d\n",
          seed, gsd, umin, umax, rc->num_refined, dbefore, dafter, 100 * removed.landmarks,
          100 * removed.cameras, rd->num_propagated);
      std::fflush(stdout);
    }
  }
  return 0;
}

}  // namespace
}  // namespace helimap::geomatch

int main(int argc, char** argv) {
  return helimap::RunCli("orbital_seeds", [&]() { return helimap::geomatch::Run(argc, argv); });
}
