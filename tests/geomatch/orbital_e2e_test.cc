// The orbital check end to end on a simulated map (papers/001; issue 8's target), over several
// seeds and orbital resolutions: an undrifted map passes without refinement; with 3 degrees / 1 m
// / 2 % of drift injected into the map's northern segment, the drifted regions score below the
// threshold, are refined and then pass, and at least 80 % of the drift is removed over every
// landmark and camera of the segment (measured against the truth). Also: the same with a
// geo-registered package whose ENU origin differs from the orbital image's.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <set>

#include "base/logging.h"
#include "geomatch/orbital_check.h"
#include "tests/geomatch/sim_map.h"

namespace helimap::geomatch {
namespace {

TEST(OrbitalE2e, DefaultOptionsPassCheck) { EXPECT_TRUE(OrbitalCheckOptions().Check().ok()); }

TEST(OrbitalE2e, OptionsCheckNamesScoreFields) {
  OrbitalCheckOptions o;
  o.score_draws = 0;
  EXPECT_NE(o.Check().message().find("score_draws"), std::string::npos);
  o = OrbitalCheckOptions();
  o.score_spread = 1.5;
  EXPECT_NE(o.Check().message().find("score_spread"), std::string::npos);
}

// Seeds and orbital resolutions over which undrifted regions must pass and drifted ones fail
// (seed 2 at 8 cm/px had an undrifted region at 0.196 with the single MST score).
class OrbitalE2eSeeds : public ::testing::TestWithParam<std::pair<int, double>> {};

TEST_P(OrbitalE2eSeeds, UndriftedPassesDriftedIsFoundAndRemoved) {
  SetMinLogLevel(LogLevel::kWarning);
  const auto [seed, gsd] = GetParam();
  // 8 m patch, landmarks over [0.5, 6.5]^2; 3 m regions are 60 px wide at 5 cm/px.
  auto m = testing::MakeSimMap(seed, gsd, 0.04, 0.5, 0.5, 6.5, 6.5);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  OrbitalCheckOptions o;
  o.roi_width_m = o.roi_height_m = 3.0;
  o.piecewise = true;  // Segment drift: a non-rigid correction (off by default since issue 14).

  featuredb::MapPackage undrifted = m->package;
  auto clean = CheckOrbital(&undrifted, m->flight.orbital, m->flight.georef, o, &m->ortho);
  ASSERT_TRUE(clean.ok()) << clean.status().ToString();
  ASSERT_EQ(clean->num_scored, 4) << FormatReport(*clean);
  EXPECT_EQ(clean->num_passed, 4) << FormatReport(*clean);
  EXPECT_EQ(clean->num_refined, 0) << FormatReport(*clean);
  EXPECT_EQ(clean->num_propagated, 0) << FormatReport(*clean);
  EXPECT_TRUE(undrifted == m->package) << "the undrifted map was changed";

  const featuredb::MapPackage truth = m->package;
  const testing::SegmentDrift drift = testing::MakeSegmentDrift(0.5, 3.5, 3.0, 1.02, 1.0, 0.0);
  const std::vector<int> drifted = testing::InjectSegmentDrift(drift, &*m);
  const std::vector<int> drifted_images = testing::ImagesNorthOf(truth, drift.y_split_m);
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
      EXPECT_FALSE(r.refined || r.propagated) << "undrifted region " << r.order << "\n" << text;
    }
    // Regions made entirely of drifted landmarks that the check can score on their own (the
    // segment's full cells; the strips past the grid lines take the nearest verified correction).
    if (!all_drifted || !r.scored || r.num_landmarks < 3000) continue;
    ++full_drifted_regions;
    EXPECT_LT(r.score_before, o.pass_threshold) << "region " << r.order << "\n" << text;
    EXPECT_TRUE(r.refined) << "region " << r.order << "\n" << text;
    EXPECT_GE(r.score_after, o.pass_threshold) << "region " << r.order << "\n" << text;
  }
  EXPECT_GE(full_drifted_regions, 2) << text;
  // Over the whole segment, strips across the grid lines included.
  const testing::DriftRemoval removed =
      testing::MeasureDriftRemoval(truth, m->package, p, drifted, drifted_images);
  EXPECT_GT(removed.mean_drift_m, 0.9);  // About 1 m of drift.
  EXPECT_GE(removed.landmarks, 0.8) << text;
  EXPECT_GE(removed.cameras, 0.8) << text;
  std::printf("seed %d, %.2f m/px: segment drift removed %.1f %% (landmarks), %.1f %% (cameras)\n",
              seed, gsd, 100 * removed.landmarks, 100 * removed.cameras);
}

INSTANTIATE_TEST_SUITE_P(SeedsAndGsds, OrbitalE2eSeeds,
                         ::testing::Values(std::make_pair(1, 0.05), std::make_pair(2, 0.05),
                                           std::make_pair(3, 0.05), std::make_pair(2, 0.08)));

// Without propagation the strips the drift pushed past the grid lines keep their drift (the
// behaviour step 5 fixes): the segment-level figure is then below 80 %.
TEST(OrbitalE2e, WithoutPropagationStripsKeepTheirDrift) {
  SetMinLogLevel(LogLevel::kWarning);
  auto m = testing::MakeSimMap(1, 0.05, 0.04, 0.5, 0.5, 6.5, 6.5);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  OrbitalCheckOptions o;
  o.roi_width_m = o.roi_height_m = 3.0;
  o.piecewise = true;  // Segment drift: a non-rigid correction (off by default since issue 14).
  o.propagate = false;
  const featuredb::MapPackage truth = m->package;
  const testing::SegmentDrift drift = testing::MakeSegmentDrift(0.5, 3.5, 3.0, 1.02, 1.0, 0.0);
  const std::vector<int> drifted = testing::InjectSegmentDrift(drift, &*m);
  featuredb::MapPackage p = m->package;
  auto report = CheckOrbital(&p, m->flight.orbital, m->flight.georef, o, &m->ortho);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  EXPECT_EQ(report->num_propagated, 0);
  EXPECT_EQ(report->num_refined, 2) << FormatReport(*report);
  const testing::DriftRemoval removed = testing::MeasureDriftRemoval(
      truth, m->package, p, drifted, testing::ImagesNorthOf(truth, drift.y_split_m));
  EXPECT_LT(removed.landmarks, 0.8) << FormatReport(*report);
}

// The package's map frame is geo-registered (an ENU origin 40 m east and 25 m south of the
// orbital image's, a map frame turned by 20 degrees and shifted): the check maps it into the
// orbital frame through geodetic coordinates and finds the map consistent, then finds and removes
// a drift injected in the map frame.
TEST(OrbitalE2e, GeoRegisteredPackageWithAnotherOriginIsChecked) {
  SetMinLogLevel(LogLevel::kWarning);
  auto m = testing::MakeSimMap(1, 0.05, 0.04, 0.5, 0.5, 6.5, 6.5);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  GeoOrigin orbital_origin;
  orbital_origin.lat_deg = 46.52;
  orbital_origin.lon_deg = 6.57;
  orbital_origin.alt_m = 420.0;
  MapGeoref georef = m->flight.georef;  // The simulator's world = ENU at orbital_origin.
  georef.geo_origin = orbital_origin;
  GeoOrigin package_origin = orbital_origin;
  GeodeticFromEnu(orbital_origin, 40.0, -25.0, 3.0, &package_origin.lat_deg,
                  &package_origin.lon_deg, &package_origin.alt_m);
  const double theta = 20.0 * M_PI / 180.0;
  const Eigen::Matrix3d r_enu_from_map =
      Eigen::AngleAxisd(theta, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Vector3d t_enu_from_map(5.0, -7.0, 0.5);
  auto map_from_world = [&](const Eigen::Vector3d& w) {
    double lat = 0, lon = 0, h = 0;
    Eigen::Vector3d enu;
    GeodeticFromEnu(orbital_origin, w.x(), w.y(), w.z(), &lat, &lon, &h);
    EnuFromGeodetic(package_origin, lat, lon, h, &enu.x(), &enu.y(), &enu.z());
    return Eigen::Vector3d(r_enu_from_map.transpose() * (enu - t_enu_from_map));
  };
  // The simulated map (world frame) re-expressed in the package's map frame, ortho included.
  struct InMapFrame {
    featuredb::MapPackage package;
    MapOrthophoto ortho;
  };
  auto to_map_frame = [&](const testing::SimMap& world) {
    InMapFrame out{world.package, world.ortho};
    featuredb::MapPackage& p = out.package;
    p.geo_frame.has_geo = true;
    p.geo_frame.origin_lat_deg = package_origin.lat_deg;
    p.geo_frame.origin_lon_deg = package_origin.lon_deg;
    p.geo_frame.origin_alt_m = package_origin.alt_m;
    const Eigen::Quaterniond q_enu_from_map(r_enu_from_map);
    p.geo_frame.enu_from_map_q = {q_enu_from_map.w(), q_enu_from_map.x(), q_enu_from_map.y(),
                                  q_enu_from_map.z()};
    p.geo_frame.enu_from_map_t = {t_enu_from_map.x(), t_enu_from_map.y(), t_enu_from_map.z()};
    for (featuredb::Landmark& l : p.landmarks) {
      const Eigen::Vector3d x =
          map_from_world(Eigen::Vector3d(l.position[0], l.position[1], l.position[2]));
      l.position = {x.x(), x.y(), x.z()};
    }
    for (featuredb::MapImage& im : p.images) {
      const Eigen::Quaterniond q(im.cam_from_map_q[0], im.cam_from_map_q[1], im.cam_from_map_q[2],
                                 im.cam_from_map_q[3]);
      const Eigen::Vector3d t(im.cam_from_map_t[0], im.cam_from_map_t[1], im.cam_from_map_t[2]);
      const Eigen::Vector3d c = map_from_world(-(q.conjugate() * t));
      // The two ENU frames 47 m apart differ by ~1e-5 rad; the map frame turns by theta.
      const Eigen::Quaterniond qm = (q * q_enu_from_map).normalized();
      const Eigen::Vector3d tm = -(qm * c);
      im.cam_from_map_q = {qm.w(), qm.x(), qm.y(), qm.z()};
      im.cam_from_map_t = {tm.x(), tm.y(), tm.z()};
    }
    // Ortho pixel -> world -> map, affine over the patch (exact to well under a millimetre).
    const auto& a = world.ortho.map_from_pixel;
    const std::vector<cv::Point2d> px = {{0, 0}, {1000, 0}, {0, 1000}};
    // map = M [u v 1]^T through three pixels.
    Eigen::Matrix3d uv;
    uv << 0, 1000, 0, 0, 0, 1000, 1, 1, 1;
    Eigen::Matrix<double, 2, 3> xy;
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d x = map_from_world(Eigen::Vector3d(
          a[0] * px[k].x + a[1] * px[k].y + a[2], a[3] * px[k].x + a[4] * px[k].y + a[5], 0.0));
      xy.col(k) = x.head<2>();
    }
    const Eigen::Matrix<double, 2, 3> mm = xy * uv.inverse();
    out.ortho.map_from_pixel = {mm(0, 0), mm(0, 1), mm(0, 2), mm(1, 0), mm(1, 1), mm(1, 2)};
    return out;
  };
  OrbitalCheckOptions o;
  o.roi_width_m = o.roi_height_m = 3.0;
  o.piecewise = true;  // Segment drift: a non-rigid correction (off by default since issue 14).
  const InMapFrame truth_map = to_map_frame(*m);
  {
    featuredb::MapPackage p = truth_map.package;
    auto r = CheckOrbital(&p, m->flight.orbital, georef, o, &truth_map.ortho);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_TRUE(r->frame.geodetic);
    EXPECT_LT(r->frame.fit_rms_m, 1e-3);
    ASSERT_GE(r->num_scored, 4) << FormatReport(*r);
    EXPECT_EQ(r->num_passed, r->num_scored) << FormatReport(*r);
    EXPECT_EQ(r->num_refined + r->num_propagated, 0) << FormatReport(*r);
    // Ignoring the geo frame (the old behaviour), the map misses the orbital image's area.
    featuredb::MapPackage q = truth_map.package;
    q.geo_frame.has_geo = false;
    auto ignored = CheckOrbital(&q, m->flight.orbital, georef, o, &truth_map.ortho);
    EXPECT_TRUE(!ignored.ok() || ignored->num_passed == 0);
  }
  // Drift in the world, as before, then expressed in the map frame.
  const featuredb::MapPackage world_truth = m->package;
  const testing::SegmentDrift drift = testing::MakeSegmentDrift(0.5, 3.5, 3.0, 1.02, 1.0, 0.0);
  const std::vector<int> drifted = testing::InjectSegmentDrift(drift, &*m);
  const InMapFrame drifted_map = to_map_frame(*m);
  featuredb::MapPackage p = drifted_map.package;
  auto r = CheckOrbital(&p, m->flight.orbital, georef, o, &drifted_map.ortho);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_GE(r->num_refined, 1) << FormatReport(*r);
  const testing::DriftRemoval removed =
      testing::MeasureDriftRemoval(truth_map.package, drifted_map.package, p, drifted,
                                   testing::ImagesNorthOf(world_truth, drift.y_split_m));
  EXPECT_GE(removed.landmarks, 0.8) << FormatReport(*r);
  EXPECT_GE(removed.cameras, 0.8) << FormatReport(*r);
  std::printf(
      "geo-registered package: segment drift removed %.1f %% (landmarks), %.1f %% "
      "(cameras)\n",
      100 * removed.landmarks, 100 * removed.cameras);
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
