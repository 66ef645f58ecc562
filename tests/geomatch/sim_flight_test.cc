// Tracking on a simulated flight over a simulated orbital image, with default settings.
#include "tests/geomatch/sim_flight.h"

#include <gtest/gtest.h>

#include "geomatch/tracking.h"

namespace helimap::geomatch {
namespace {

TEST(SimFlight, NinetyPercentOfFramesWithinTwoOrbitalPixels) {
  testing::SimFlightOptions fo;
  fo.seed = 1;
  fo.orbital_gsd_m = 0.03;  // Video frames are 1.75 cm/px: the orbital is 1.7x coarser.
  fo.video_fps = 2.0;
  auto flight = testing::MakeSimFlight(fo);
  ASSERT_TRUE(flight.ok()) << flight.status().ToString();
  ASSERT_GE(flight->frames.size(), 30u);
  auto tracker = MapImageTracker::Create(flight->orbital, TrackerOptions());
  ASSERT_TRUE(tracker.ok()) << tracker.status().ToString();
  int within = 0;
  for (size_t i = 0; i < flight->frames.size(); ++i) {
    const FrameResult r = tracker->Track(flight->frames[i], static_cast<int>(i));
    if (r.success && std::hypot(r.position_px.x - flight->truth_px[i].x,
                                r.position_px.y - flight->truth_px[i].y) <= 2.0) {
      ++within;
    }
  }
  EXPECT_GE(within, 0.9 * flight->frames.size())
      << within << " of " << flight->frames.size() << " frames within 2 orbital pixels";
}

}  // namespace
}  // namespace helimap::geomatch
