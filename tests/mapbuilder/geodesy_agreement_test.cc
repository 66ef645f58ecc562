// The project's GeographicLib-free geodesy (featuredb/geodesy.h, used by the rover, the simulator,
// geomatch and the tiler) agrees with GeographicLib (mapbuilder's geo::EnuConverter and
// GeographicLib::Geocentric) to < 0.1 mm for points up to 50 km from origins on WGS84 and Mars at
// latitudes up to +-89.9 deg and heights from -10 km to +100 km.
#include <gtest/gtest.h>

#include <GeographicLib/Geocentric.hpp>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "featuredb/geodesy.h"
#include "mapbuilder/geo_registration.h"

namespace helimap {
namespace {

constexpr double kToleranceM = 1e-4;  // 0.1 mm.

struct Planet {
  featuredb::Ellipsoid shared;
  geo::Ellipsoid builder;
};

std::vector<Planet> Planets() {
  Planet earth{featuredb::Ellipsoid::Wgs84(), geo::Ellipsoid::Wgs84()};
  // The same a, f on both sides (geo::Ellipsoid::Mars() takes f from b = 3376.20 km).
  Planet mars{featuredb::Ellipsoid::Mars(), geo::Ellipsoid::Mars()};
  mars.shared.f = mars.builder.f;
  return {earth, mars};
}

// Metres between two geodetic points, measured in the ENU frame of `frame` (so that a longitude
// difference near a pole counts as the distance it is).
double GeodeticDistanceM(const featuredb::EnuFrame& frame, const featuredb::Geodetic& a,
                         const geo::Geodetic& b) {
  const featuredb::Vec3 pa = frame.ToEnu(a);
  const featuredb::Vec3 pb = frame.ToEnu({b.lat_deg, b.lon_deg, b.alt_m});
  return std::hypot(pa[0] - pb[0], pa[1] - pb[1], pa[2] - pb[2]);
}

TEST(GeodesyAgreement, EcefMatchesGeographicLibGeocentric) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> lat(-90.0, 90.0), lon(-180.0, 180.0),
      h(-10000.0, 100000.0);
  for (const Planet& p : Planets()) {
    const GeographicLib::Geocentric gl(p.builder.a_m, p.builder.f);
    double worst_fwd = 0, worst_inv = 0;
    for (int i = 0; i < 3000; ++i) {
      const featuredb::Geodetic g = {i < 4 ? (i % 2 ? 90.0 : -90.0) : lat(rng), lon(rng), h(rng)};
      double x, y, z;
      gl.Forward(g.lat_deg, g.lon_deg, g.alt_m, x, y, z);
      const featuredb::Vec3 ours = featuredb::EcefFromGeodetic(p.shared, g);
      worst_fwd = std::max(worst_fwd, std::hypot(ours[0] - x, ours[1] - y, ours[2] - z));
      double rlat, rlon, rh;
      gl.Reverse(x, y, z, rlat, rlon, rh);
      const featuredb::Geodetic back = featuredb::GeodeticFromEcef(p.shared, {x, y, z});
      // Compare the two inverses as positions (both forwarded by GeographicLib).
      double bx, by, bz, gx, gy, gz;
      gl.Forward(back.lat_deg, back.lon_deg, back.alt_m, bx, by, bz);
      gl.Forward(rlat, rlon, rh, gx, gy, gz);
      worst_inv = std::max(worst_inv, std::hypot(bx - gx, by - gy, bz - gz));
      EXPECT_NEAR(back.alt_m, rh, kToleranceM) << p.shared.name << " " << g.lat_deg;
    }
    EXPECT_LT(worst_fwd, kToleranceM) << p.shared.name;
    EXPECT_LT(worst_inv, kToleranceM) << p.shared.name;
  }
}

TEST(GeodesyAgreement, EnuMatchesEnuConverterWithin50Km) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (const Planet& p : Planets()) {
    double worst_to = 0, worst_from = 0;
    for (double lat : {-89.9, -60.0, -18.4, 0.0, 34.2, 70.0, 89.9}) {
      for (double alt : {-10000.0, -2500.0, 0.0, 350.0, 100000.0}) {
        const geo::Geodetic origin{lat, 77.45 + lat, alt};
        auto reference = geo::EnuConverter::Create(p.builder, origin);
        ASSERT_TRUE(reference.ok()) << reference.status().ToString();
        auto shared = featuredb::EnuFrame::Create(p.shared, {lat, 77.45 + lat, alt});
        ASSERT_TRUE(shared.ok()) << shared.status().ToString();
        for (int i = 0; i < 60; ++i) {
          // Up to 50 km away horizontally (the corners of the square included), +-3 km vertically.
          const double r = i < 4 ? 35355.0 : 35355.0 * u(rng);
          const featuredb::Vec3 enu = {i < 4 ? (i % 2 ? r : -r) : r,
                                       i < 4 ? (i < 2 ? r : -r) : 35355.0 * u(rng),
                                       3000.0 * u(rng)};
          // ENU -> geodetic.
          const geo::Geodetic ref_g = reference->FromEnu(Eigen::Vector3d(enu[0], enu[1], enu[2]));
          const featuredb::Geodetic our_g = shared->FromEnu(enu);
          const double d_from = GeodeticDistanceM(*shared, our_g, ref_g);
          worst_from = std::max(worst_from, d_from);
          EXPECT_LT(d_from, kToleranceM) << p.shared.name << " lat " << lat << " alt " << alt;
          EXPECT_NEAR(our_g.alt_m, ref_g.alt_m, kToleranceM);
          // Geodetic -> ENU, from GeographicLib's geodetic point.
          const Eigen::Vector3d ref_enu = reference->ToEnu(ref_g);
          const featuredb::Vec3 our_enu =
              shared->ToEnu({ref_g.lat_deg, ref_g.lon_deg, ref_g.alt_m});
          const double d_to = std::hypot(our_enu[0] - ref_enu.x(), our_enu[1] - ref_enu.y(),
                                         our_enu[2] - ref_enu.z());
          worst_to = std::max(worst_to, d_to);
          EXPECT_LT(d_to, kToleranceM) << p.shared.name << " lat " << lat << " alt " << alt;
        }
      }
    }
    // Printed for the record (docs/coordinate_frames.md quotes these figures).
    std::printf("%s: worst ENU->geodetic %.3g m, geodetic->ENU %.3g m\n", p.shared.name.c_str(),
                worst_from, worst_to);
  }
}

TEST(GeodesyAgreement, GeoFrameMapPointsMatchTheBuilderChain) {
  // A package-like similarity: the builder maps map -> ENU with its Similarity and EnuConverter;
  // the rover uses featuredb::GeoFrameConverter on the stored GeoFrame.
  for (const Planet& p : Planets()) {
    featuredb::GeoFrame geo;
    geo.has_geo = true;
    geo.ellipsoid = p.shared;
    geo.origin_lat_deg = -45.5;
    geo.origin_lon_deg = 170.25;
    geo.origin_alt_m = 1200;
    geo.enu_from_map_scale = 0.75;
    const Eigen::Quaterniond q =
        Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, -0.1, 1.0).normalized()));
    geo.enu_from_map_q = {q.w(), q.x(), q.y(), q.z()};
    geo.enu_from_map_t = {250.0, -125.0, 4.0};
    auto conv = featuredb::GeoFrameConverter::Create(geo);
    ASSERT_TRUE(conv.ok()) << conv.status().ToString();
    auto reference = geo::EnuConverter::Create(p.builder, {-45.5, 170.25, 1200});
    ASSERT_TRUE(reference.ok());
    for (const Eigen::Vector3d& m : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(40000, -30000, 20),
                                     Eigen::Vector3d(-12345.6, 789.0, -50)}) {
      const Eigen::Vector3d enu = 0.75 * (q * m) + Eigen::Vector3d(250.0, -125.0, 4.0);
      const geo::Geodetic ref_g = reference->FromEnu(enu);
      const featuredb::Geodetic our_g = conv->GeodeticFromMap({m.x(), m.y(), m.z()});
      EXPECT_LT(GeodeticDistanceM(conv->enu_frame(), our_g, ref_g), kToleranceM);
      const featuredb::Vec3 back =
          conv->MapFromGeodetic({ref_g.lat_deg, ref_g.lon_deg, ref_g.alt_m});
      EXPECT_LT(std::hypot(back[0] - m.x(), back[1] - m.y(), back[2] - m.z()), kToleranceM);
    }
  }
}

}  // namespace
}  // namespace helimap
