// Tracking on a simulated flight over a simulated orbital image, with default settings.
#include "tests/geomatch/sim_flight.h"

#include <gtest/gtest.h>

#include "geomatch/tracking.h"

namespace helimap::geomatch {
namespace {

// Frames of `flight` tracked within 2 orbital pixels of the truth with `options`.
int FramesWithinTwoPixels(const testing::SimFlight& flight, const TrackerOptions& options) {
  auto tracker = MapImageTracker::Create(flight.orbital, options);
  EXPECT_TRUE(tracker.ok()) << tracker.status().ToString();
  if (!tracker.ok()) return 0;
  int within = 0;
  for (size_t i = 0; i < flight.frames.size(); ++i) {
    const FrameResult r = tracker->Track(flight.frames[i], static_cast<int>(i));
    if (r.success && std::hypot(r.position_px.x - flight.truth_px[i].x,
                                r.position_px.y - flight.truth_px[i].y) <= 2.0) {
      ++within;
    }
  }
  return within;
}

testing::SimFlightOptions Flight(sim::TerrainType terrain, uint64_t seed) {
  testing::SimFlightOptions fo;
  fo.terrain = terrain;
  fo.seed = seed;
  fo.orbital_gsd_m = 0.03;  // Video frames are 1.75 cm/px: the orbital is 1.7x coarser.
  fo.video_fps = 2.0;
  return fo;
}

TEST(SimFlight, NinetyPercentOfFramesWithinTwoOrbitalPixels) {
  auto flight = testing::MakeSimFlight(Flight(sim::TerrainType::kRich, 1));
  ASSERT_TRUE(flight.ok()) << flight.status().ToString();
  ASSERT_GE(flight->frames.size(), 30u);
  const int within = FramesWithinTwoPixels(*flight, TrackerOptions());
  EXPECT_GE(within, 0.9 * flight->frames.size())
      << within << " of " << flight->frames.size() << " frames within 2 orbital pixels";
}

TEST(SimFlight, AdaptiveThresholdTracksFeaturePoorTerrain) {
  // Feature-poor ground: at the paper's fixed Hessian 6000 a 256x192 frame keeps ~60 features and
  // about half the frames fail (measured 29 % within 2 px); re-detecting at lower thresholds until
  // 1000 features (the floor, 6000/64, gives ~320) tracks >= 90 % (measured 97.6 %).
  auto flight = testing::MakeSimFlight(Flight(sim::TerrainType::kPoor, 1));
  ASSERT_TRUE(flight.ok()) << flight.status().ToString();
  const double n = static_cast<double>(flight->frames.size());
  const int fixed = FramesWithinTwoPixels(*flight, TrackerOptions());
  TrackerOptions adaptive;
  adaptive.min_features = 1000;
  const int adapted = FramesWithinTwoPixels(*flight, adaptive);
  EXPECT_LT(fixed, 0.6 * n) << "the fixed threshold unexpectedly tracks poor terrain";
  EXPECT_GE(adapted, 0.9 * n) << adapted << " of " << n << " frames within 2 orbital pixels";
}

}  // namespace
}  // namespace helimap::geomatch
