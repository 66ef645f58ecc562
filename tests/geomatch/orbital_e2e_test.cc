// The orbital check end to end on a simulated map (papers/001; issue 8's target): an undrifted
// map passes without refinement; with 3 degrees / 1 m / 2 % of drift injected into the map's
// northern segment, the drifted regions score below the threshold, ICP removes at least 80 % of
// their drift and they then pass.
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <set>

#include "base/logging.h"
#include "geomatch/orbital_check.h"
#include "tests/geomatch/sim_map.h"

namespace helimap::geomatch {
namespace {

TEST(OrbitalE2e, DefaultOptionsPassCheck) { EXPECT_TRUE(OrbitalCheckOptions().Check().ok()); }

TEST(OrbitalE2e, UndriftedPassesDriftedIsFoundAndRemoved) {
  SetMinLogLevel(LogLevel::kWarning);
  // 8 m patch, landmarks over [0.5, 6.5]^2, orbital 5 cm/px (3 m regions are 60 px wide).
  auto m = testing::MakeSimMap(1, 0.05, 0.04, 0.5, 0.5, 6.5, 6.5);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  OrbitalCheckOptions o;
  o.roi_width_m = o.roi_height_m = 3.0;

  featuredb::MapPackage undrifted = m->package;
  auto clean = CheckOrbital(&undrifted, m->flight.orbital, m->flight.georef, o, &m->ortho);
  ASSERT_TRUE(clean.ok()) << clean.status().ToString();
  ASSERT_EQ(clean->num_scored, 4) << FormatReport(*clean);
  EXPECT_EQ(clean->num_passed, 4) << FormatReport(*clean);
  EXPECT_EQ(clean->num_refined, 0) << FormatReport(*clean);
  for (size_t i = 0; i < undrifted.landmarks.size(); ++i) {
    ASSERT_EQ(undrifted.landmarks[i].position, m->package.landmarks[i].position);
  }

  const featuredb::MapPackage truth = m->package;
  const testing::SegmentDrift drift = testing::MakeSegmentDrift(0.5, 3.5, 3.0, 1.02, 1.0, 0.0);
  const std::vector<int> drifted = testing::InjectSegmentDrift(drift, &*m);
  featuredb::MapPackage p = m->package;
  auto plan = PlanRegions(p, o);
  ASSERT_TRUE(plan.ok());
  auto report = CheckOrbital(&p, m->flight.orbital, m->flight.georef, o, &m->ortho);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  const std::string text = FormatReport(*report);
  const std::set<int> drifted_set(drifted.begin(), drifted.end());
  int full_drifted_regions = 0;
  for (const RegionReport& r : report->regions) {
    const int cell = r.row * plan->cols + r.col;
    int n_drifted = 0;
    for (int i : plan->landmarks[cell]) n_drifted += drifted_set.count(i) ? 1 : 0;
    const bool all_drifted = n_drifted == static_cast<int>(plan->landmarks[cell].size());
    if (n_drifted == 0 && r.scored) {
      EXPECT_TRUE(r.passed) << "undrifted region " << r.order << "\n" << text;
      EXPECT_FALSE(r.refined) << "undrifted region " << r.order << "\n" << text;
    }
    // Regions made entirely of drifted landmarks that the check can score (the segment's
    // full cells; narrow strips past the grid lines are below min_coverage).
    if (!all_drifted || !r.scored || r.num_landmarks < 3000) continue;
    ++full_drifted_regions;
    EXPECT_LT(r.score_before, o.pass_threshold) << "region " << r.order << "\n" << text;
    EXPECT_TRUE(r.refined) << "region " << r.order << "\n" << text;
    EXPECT_GE(r.score_after, o.pass_threshold) << "region " << r.order << "\n" << text;
    double before = 0, after = 0;
    for (int i : plan->landmarks[cell]) {
      before += std::hypot(m->package.landmarks[i].position[0] - truth.landmarks[i].position[0],
                           m->package.landmarks[i].position[1] - truth.landmarks[i].position[1]);
      after += std::hypot(p.landmarks[i].position[0] - truth.landmarks[i].position[0],
                          p.landmarks[i].position[1] - truth.landmarks[i].position[1]);
    }
    EXPECT_GT(before / plan->landmarks[cell].size(), 0.9);  // About 1 m of drift.
    EXPECT_LE(after, 0.2 * before)
        << "region " << r.order << ": ICP removed only " << 100 * (1 - after / before) << " %\n"
        << text;
  }
  EXPECT_GE(full_drifted_regions, 2) << text;
}

TEST(OrbitalE2e, RejectsBadOrthophoto) {
  featuredb::MapPackage p;
  featuredb::Landmark l;
  l.position = {1, 1, 0};
  p.landmarks.push_back(l);
  MapGeoref g;
  g.world_from_pixel = {0.05, 0, 0, 0, -0.05, 8};
  MapOrthophoto bad;
  bad.bgr = cv::Mat(10, 10, CV_8UC1, cv::Scalar(0));
  OrbitalCheckOptions o;
  o.roi_width_m = 2;
  auto r = CheckOrbital(&p, cv::Mat(160, 160, CV_8UC3, cv::Scalar::all(90)), g, o, &bad);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("orthophoto"), std::string::npos);
}

TEST(OrbitalE2e, OrthophotoFromTilePatchesMosaicsAndRejectsGarbage) {
  featuredb::MapPackage p;
  EXPECT_EQ(OrthophotoFromTilePatches(p).status().code(), StatusCode::kNotFound);
  cv::Mat a(20, 30, CV_8UC3, cv::Scalar(10, 20, 30)), b(20, 30, CV_8UC3, cv::Scalar(40, 50, 60));
  std::vector<uint8_t> ea, eb;
  ASSERT_TRUE(cv::imencode(".png", a, ea));
  ASSERT_TRUE(cv::imencode(".png", b, eb));
  featuredb::Tile ta, tb;
  ta.ortho_format = tb.ortho_format = "png";
  ta.ortho_patch = ea;
  tb.ortho_patch = eb;
  ta.map_from_pixel = {0.1, 0, 0.0, 0, -0.1, 2.0};
  tb.map_from_pixel = {0.1, 0, 3.0, 0, -0.1, 2.0};  // 30 px east of the first.
  tb.col = 1;
  p.tiles = {ta, tb};
  auto o = OrthophotoFromTilePatches(p);
  ASSERT_TRUE(o.ok()) << o.status().ToString();
  EXPECT_EQ(o->bgr.cols, 60);
  EXPECT_EQ(o->bgr.rows, 20);
  EXPECT_EQ(o->bgr.at<cv::Vec3b>(5, 45), cv::Vec3b(40, 50, 60));
  EXPECT_EQ(o->bgr.at<cv::Vec3b>(5, 5), cv::Vec3b(10, 20, 30));
  EXPECT_EQ(o->map_from_pixel[2], 0.0);
  p.tiles[1].map_from_pixel[2] = 3.025;  // Off the grid by a quarter pixel.
  EXPECT_EQ(OrthophotoFromTilePatches(p).status().code(), StatusCode::kInvalidArgument);
  p.tiles[1].map_from_pixel[2] = 3.0;
  p.tiles[1].ortho_patch = {1, 2, 3};
  auto garbage = OrthophotoFromTilePatches(p);
  ASSERT_FALSE(garbage.ok());
  EXPECT_NE(garbage.status().message().find("tile 1,0"), std::string::npos);
}

}  // namespace
}  // namespace helimap::geomatch
