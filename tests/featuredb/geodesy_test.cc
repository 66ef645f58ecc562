// featuredb/geodesy.h: known ECEF values, round trips at all latitudes (poles included) and heights
// from -10 km to +100 km on WGS84 and Mars, ENU axes, the GeoFrame similarity, rejected inputs.
#include "featuredb/geodesy.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace helimap {
namespace featuredb {
namespace {

constexpr double kPi = 3.14159265358979323846;

double Distance(const Vec3& a, const Vec3& b) {
  return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                   (a[2] - b[2]) * (a[2] - b[2]));
}

double Dms(double d, double m, double s) { return d + m / 60.0 + s / 3600.0; }

TEST(Geodesy, KnownWgs84EcefValues) {
  const Ellipsoid w = Ellipsoid::Wgs84();
  const double b = 6356752.314245179;  // WGS84 polar radius, a (1 - f).
  EXPECT_NEAR(Distance(EcefFromGeodetic(w, {0, 0, 0}), {6378137.0, 0, 0}), 0.0, 1e-9);
  EXPECT_NEAR(Distance(EcefFromGeodetic(w, {0, 90, 0}), {0, 6378137.0, 0}), 0.0, 1e-9);
  EXPECT_NEAR(Distance(EcefFromGeodetic(w, {0, 180, 100}), {-6378237.0, 0, 0}), 0.0, 1e-9);
  EXPECT_NEAR(Distance(EcefFromGeodetic(w, {90, 0, 0}), {0, 0, b}), 0.0, 1e-8);
  EXPECT_NEAR(Distance(EcefFromGeodetic(w, {-90, 0, -10}), {0, 0, -b + 10}), 0.0, 1e-8);
  // EPSG Guidance Note 7-2, geographic/geocentric conversion example (WGS 84):
  // 53d48'33.820"N 2d07'46.380"E h = 73.0 m -> (3771793.968, 140253.342, 5124304.349) m.
  const Geodetic epsg = {Dms(53, 48, 33.820), Dms(2, 7, 46.380), 73.0};
  const Vec3 x = EcefFromGeodetic(w, epsg);
  EXPECT_NEAR(x[0], 3771793.968, 1e-3);
  EXPECT_NEAR(x[1], 140253.342, 1e-3);
  EXPECT_NEAR(x[2], 5124304.349, 1e-3);
  const Geodetic back = GeodeticFromEcef(w, {3771793.968, 140253.342, 5124304.349});
  EXPECT_NEAR(back.lat_deg, epsg.lat_deg, 1e-8);  // 1e-8 deg ~ 1 mm.
  EXPECT_NEAR(back.lon_deg, epsg.lon_deg, 1e-8);
  EXPECT_NEAR(back.alt_m, 73.0, 1e-3);
  // Mars (IAU 2000): equatorial radius on the equator, polar radius at the pole.
  const Ellipsoid m = Ellipsoid::Mars();
  EXPECT_NEAR(Distance(EcefFromGeodetic(m, {0, 0, 0}), {3396190.0, 0, 0}), 0.0, 1e-9);
  EXPECT_NEAR(EcefFromGeodetic(m, {90, 0, 0})[2], 3396190.0 * (1 - m.f), 1e-8);
  EXPECT_NEAR(EcefFromGeodetic(m, {90, 0, 0})[2], 3376200.0, 0.01);
}

TEST(Geodesy, GeodeticEcefRoundTripAllLatitudesAndHeights) {
  for (const Ellipsoid& e : {Ellipsoid::Wgs84(), Ellipsoid::Mars()}) {
    double worst_m = 0;
    for (double lat : {-90.0, -89.9999999, -89.9, -75.0, -45.0, -10.0, 0.0, 1e-9, 18.44, 34.2, 60.0,
                       89.9, 89.9999999, 90.0}) {
      for (double lon : {-180.0, -118.17, 0.0, 77.45, 135.0, 180.0}) {
        for (double h : {-10000.0, -2500.0, 0.0, 350.0, 10000.0, 100000.0}) {
          const Geodetic g = {lat, lon, h};
          const Vec3 x = EcefFromGeodetic(e, g);
          const Geodetic r = GeodeticFromEcef(e, x);
          // Compare positions, not angles: the longitude of a pole is arbitrary.
          const double d = Distance(EcefFromGeodetic(e, r), x);
          worst_m = std::max(worst_m, d);
          EXPECT_NEAR(r.alt_m, h, 1e-6) << e.name << " " << lat << " " << lon << " " << h;
          EXPECT_NEAR(r.lat_deg, lat, 1e-12) << e.name << " " << lat << " " << lon << " " << h;
          if (std::abs(lat) <= 89.9) {
            EXPECT_NEAR(std::remainder(r.lon_deg - lon, 360.0), 0.0, 1e-11) << e.name << lat;
          }
        }
      }
    }
    EXPECT_LT(worst_m, 1e-6) << e.name;
  }
}

TEST(Geodesy, EcefGeodeticRoundTripRandomShells) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (const Ellipsoid& e : {Ellipsoid::Wgs84(), Ellipsoid::Mars()}) {
    for (int i = 0; i < 2000; ++i) {
      // Random direction, radius from 50 km below to 200 km above the equatorial radius.
      Vec3 dir = {u(rng), u(rng), u(rng)};
      const double n = std::sqrt(dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]);
      const double radius = e.a_m + 125000.0 * u(rng) + 75000.0;
      const Vec3 x = {dir[0] / n * radius, dir[1] / n * radius, dir[2] / n * radius};
      const Geodetic g = GeodeticFromEcef(e, x);
      ASSERT_LE(std::abs(g.lat_deg), 90.0);
      ASSERT_GT(g.lon_deg, -180.0 - 1e-12);
      ASSERT_LE(g.lon_deg, 180.0);
      EXPECT_LT(Distance(EcefFromGeodetic(e, g), x), 1e-6) << e.name << " " << i;
    }
  }
}

TEST(Geodesy, LongitudeIsPeriodicAndNormalizedOnOutput) {
  const Ellipsoid w = Ellipsoid::Wgs84();
  EXPECT_LT(Distance(EcefFromGeodetic(w, {12, 190, 5}), EcefFromGeodetic(w, {12, -170, 5})), 1e-8);
  EXPECT_NEAR(GeodeticFromEcef(w, EcefFromGeodetic(w, {12, 190, 5})).lon_deg, -170.0, 1e-12);
  EXPECT_NEAR(GeodeticFromEcef(w, EcefFromGeodetic(w, {-3, 540, 5})).lon_deg, 180.0, 1e-12);
}

TEST(Geodesy, EnuFrameAxesAndRoundTrips) {
  const Ellipsoid w = Ellipsoid::Wgs84();
  // At (0, 0): east = ECEF +y, north = +z, up = +x.
  auto f0 = EnuFrame::Create(w, {0, 0, 0});
  ASSERT_TRUE(f0.ok()) << f0.status().ToString();
  EXPECT_LT(Distance(f0->EnuFromEcef({6378137.0, 10, 20}), {10, 20, 0}), 1e-9);
  EXPECT_LT(Distance(f0->EcefFromEnu({1, 2, 3}), {6378140.0, 1, 2}), 1e-9);
  for (const Ellipsoid& e : {Ellipsoid::Wgs84(), Ellipsoid::Mars()}) {
    for (double lat : {-90.0, -89.9, -33.0, 0.0, 18.44, 89.9, 90.0}) {
      const Geodetic o = {lat, 77.45, -2500.0};
      auto f = EnuFrame::Create(e, o);
      ASSERT_TRUE(f.ok()) << f.status().ToString();
      EXPECT_LT(Distance(f->ToEnu(o), {0, 0, 0}), 1e-8);
      // Straight up from the origin is +z.
      EXPECT_LT(Distance(f->ToEnu({lat, 77.45, -2400.0}), {0, 0, 100}), 1e-8) << e.name << lat;
      for (const Vec3& p : std::initializer_list<Vec3>{
               {123.4, -56.7, 8.9}, {50000, 0, 0}, {0, -50000, 300}, {-35355, 35355, -1000}}) {
        const Geodetic g = f->FromEnu(p);
        EXPECT_LT(Distance(f->ToEnu(g), p), 1e-6) << e.name << " " << lat;
      }
      if (std::abs(lat) < 90) {
        // 1 km north moves the latitude by 1 km / (M + h), M = a (1 - e^2) / (1 - e^2 sin^2)^1.5
        // the meridional radius of curvature.
        const double e2 = e.f * (2 - e.f), s = std::sin(lat * kPi / 180.0);
        const double m = e.a_m * (1 - e2) / std::pow(1 - e2 * s * s, 1.5);
        EXPECT_NEAR(f->FromEnu({0, 1000, 0}).lat_deg - lat, 1000.0 / (m + o.alt_m) * 180.0 / kPi,
                    1e-7);
        EXPECT_GT(f->FromEnu({1000, 0, 0}).lon_deg, 77.45);  // East.
      }
    }
  }
}

TEST(Geodesy, GeoFrameConverterAppliesTheSimilarity) {
  GeoFrame geo;
  geo.has_geo = true;
  geo.ellipsoid = Ellipsoid::Mars();
  geo.origin_lat_deg = 18.44;
  geo.origin_lon_deg = 77.45;
  geo.origin_alt_m = -2500;
  geo.enu_from_map_scale = 2.0;
  // 90 deg about z (map x -> ENU north), slightly off unit length: the converter normalizes.
  const double c = std::sqrt(0.5) * 1.0002;
  geo.enu_from_map_q = {c, 0, 0, c};
  geo.enu_from_map_t = {10, -20, 5};
  auto conv = GeoFrameConverter::Create(geo);
  ASSERT_TRUE(conv.ok()) << conv.status().ToString();
  EXPECT_LT(Distance(conv->EnuFromMap({1, 0, 0}), {10, -18, 5}), 1e-12);
  EXPECT_LT(Distance(conv->EnuFromMap({0, 1, 3}), {8, -20, 11}), 1e-12);
  EXPECT_LT(Distance(conv->MapFromEnu({8, -20, 11}), {0, 1, 3}), 1e-12);
  const Geodetic o = conv->GeodeticFromMap({10, 5, -2.5});  // ENU (0, 0, 0).
  EXPECT_NEAR(o.lat_deg, 18.44, 1e-12);
  EXPECT_NEAR(o.lon_deg, 77.45, 1e-12);
  EXPECT_NEAR(o.alt_m, -2500, 1e-6);
  for (const Vec3& m :
       std::initializer_list<Vec3>{{0, 0, 0}, {1234.5, -678.9, 12}, {-20000, 5, 0}}) {
    EXPECT_LT(Distance(conv->MapFromGeodetic(conv->GeodeticFromMap(m)), m), 1e-6);
  }
  EXPECT_LT(Distance(conv->EnuFromMap({7, 8, 9}),
                     conv->enu_frame().ToEnu(conv->GeodeticFromMap({7, 8, 9}))),
            1e-6);
}

TEST(Geodesy, RejectsInvalidInputs) {
  Ellipsoid bad = Ellipsoid::Wgs84();
  bad.a_m = 0;
  EXPECT_FALSE(CheckEllipsoid(bad).ok());
  bad.a_m = std::nan("");
  EXPECT_NE(CheckEllipsoid(bad).message().find("a_m"), std::string::npos);
  bad = Ellipsoid::Mars();
  bad.f = 1.0;
  EXPECT_NE(CheckEllipsoid(bad).message().find("f must"), std::string::npos);
  bad.f = -0.01;
  EXPECT_FALSE(CheckEllipsoid(bad).ok());
  EXPECT_TRUE(CheckEllipsoid(Ellipsoid::Wgs84()).ok());
  EXPECT_TRUE(CheckEllipsoid(Ellipsoid::Mars()).ok());

  EXPECT_TRUE(CheckGeodetic({-90, 400, -10000}).ok());
  EXPECT_NE(CheckGeodetic({90.001, 0, 0}).message().find("lat_deg"), std::string::npos);
  EXPECT_FALSE(CheckGeodetic({std::nan(""), 0, 0}).ok());
  EXPECT_NE(CheckGeodetic({0, INFINITY, 0}).message().find("lon_deg"), std::string::npos);
  EXPECT_NE(CheckGeodetic({0, 0, std::nan("")}).message().find("alt_m"), std::string::npos);

  auto f = EnuFrame::Create(Ellipsoid::Wgs84(), {91, 0, 0});
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(f.status().message().find("ENU origin"), std::string::npos) << f.status().message();
  Ellipsoid zero = Ellipsoid::Wgs84();
  zero.a_m = -1;
  EXPECT_FALSE(EnuFrame::Create(zero, {0, 0, 0}).ok());

  GeoFrame local;  // has_geo == false
  auto c = GeoFrameConverter::Create(local);
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), StatusCode::kFailedPrecondition);
  GeoFrame geo;
  geo.has_geo = true;
  geo.enu_from_map_scale = 0;
  EXPECT_EQ(GeoFrameConverter::Create(geo).status().code(), StatusCode::kInvalidArgument);
  geo.enu_from_map_scale = 1;
  geo.enu_from_map_q = {0.5, 0, 0, 0};
  EXPECT_FALSE(GeoFrameConverter::Create(geo).ok());
  geo.enu_from_map_q = {1, 0, 0, 0};
  geo.origin_lat_deg = -95;
  EXPECT_FALSE(GeoFrameConverter::Create(geo).ok());
  geo.origin_lat_deg = -90;
  EXPECT_TRUE(GeoFrameConverter::Create(geo).ok());

  // The centre of the planet and non-finite points have no geodetic coordinates.
  const Geodetic centre = GeodeticFromEcef(Ellipsoid::Wgs84(), {0, 0, 0});
  EXPECT_TRUE(std::isnan(centre.lat_deg) && std::isnan(centre.lon_deg) && std::isnan(centre.alt_m));
  EXPECT_TRUE(std::isnan(GeodeticFromEcef(Ellipsoid::Wgs84(), {INFINITY, 0, 0}).alt_m));
  EXPECT_TRUE(std::isnan(GeodeticFromEcef(Ellipsoid::Wgs84(), {1e6, std::nan(""), 0}).lat_deg));
}

}  // namespace
}  // namespace featuredb
}  // namespace helimap
