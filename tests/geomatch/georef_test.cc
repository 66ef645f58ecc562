#include "geomatch/georef.h"

#include <gtest/gtest.h>

#include "base/file_util.h"

namespace helimap::geomatch {
namespace {

TEST(Georef, GeodeticRoundTripAndOriginMapping) {
  GeoOrigin o;
  o.lat_deg = 34.2;
  o.lon_deg = -118.17;
  o.alt_m = 350;
  double lat, lon, alt;
  GeodeticFromEnu(o, 0, 0, 0, &lat, &lon, &alt);
  EXPECT_NEAR(lat, o.lat_deg, 1e-10);
  EXPECT_NEAR(lon, o.lon_deg, 1e-10);
  EXPECT_NEAR(alt, o.alt_m, 1e-6);
  GeodeticFromEnu(o, 120.0, -45.0, 3.0, &lat, &lon, &alt);
  EXPECT_GT(lon, o.lon_deg);  // East.
  EXPECT_LT(lat, o.lat_deg);  // South.
  double e, n, u;
  EnuFromGeodetic(o, lat, lon, alt, &e, &n, &u);
  EXPECT_NEAR(e, 120.0, 1e-6);
  EXPECT_NEAR(n, -45.0, 1e-6);
  EXPECT_NEAR(u, 3.0, 1e-6);
  // One degree of latitude is about 110.9 km at 34 deg on WGS84.
  GeodeticFromEnu(o, 0, 110922.0, 0, &lat, &lon, &alt);
  EXPECT_NEAR(lat - o.lat_deg, 1.0, 2e-3);
}

TEST(Georef, ParsesAffineAndGeoOriginAndRejectsBadFiles) {
  auto g = ParseGeorefJson(
      "{\"gsd_m\":0.1,\"world_from_pixel\":[0.1,0,0,0,-0.1,8],\"geo_origin\":{\"ellipsoid\":"
      "{\"name\":\"Mars2000\",\"a\":3396190,\"f\":0.005886},\"lat\":18.4,\"lon\":77.5,\"alt\":0}}",
      "o.json");
  ASSERT_TRUE(g.ok()) << g.status().ToString();
  EXPECT_NEAR(g->GsdM(), 0.1, 1e-12);
  ASSERT_TRUE(g->geo_origin.has_value());
  EXPECT_EQ(g->geo_origin->ellipsoid, "Mars2000");
  const cv::Point2d w = g->WorldFromPixel({10, 20});
  EXPECT_NEAR(w.x, 1.0, 1e-12);
  EXPECT_NEAR(w.y, 6.0, 1e-12);
  cv::Point2d p;
  ASSERT_TRUE(g->PixelFromWorld(w, &p));
  EXPECT_NEAR(p.x, 10, 1e-9);
  EXPECT_NEAR(p.y, 20, 1e-9);
  EXPECT_TRUE(ParseGeorefJson("{\"map_from_pixel\":[1,0,0,0,-1,0]}", "m.json").ok());
  for (const char* bad : {"not json", "[]", "{}", "{\"world_from_pixel\":[1,2,3]}",
                          "{\"world_from_pixel\":[0,0,0,0,0,0]}",
                          "{\"world_from_pixel\":[1,0,0,0,1,0],\"geo_origin\":{\"lat\":100,"
                          "\"lon\":0}}"}) {
    auto r = ParseGeorefJson(bad, "bad.json");
    EXPECT_FALSE(r.ok()) << bad;
    if (!r.ok()) {
      EXPECT_NE(r.status().message().find("bad.json"), std::string::npos);
    }
  }
}

TEST(Georef, FindsTheJsonBesideTheImage) {
  const std::string dir = ::testing::TempDir() + "/geomatch_georef";
  ASSERT_TRUE(CreateDirectories(dir).ok());
  auto none = FindGeorefBeside(dir + "/absent.png");
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());
  ASSERT_TRUE(
      WriteFileAtomically(dir + "/orbital.json", "{\"world_from_pixel\":[0.5,0,0,0,-0.5,4]}").ok());
  auto found = FindGeorefBeside(dir + "/orbital.png");
  ASSERT_TRUE(found.ok());
  ASSERT_TRUE(found->has_value());
  EXPECT_NEAR((*found)->GsdM(), 0.5, 1e-12);
  ASSERT_TRUE(WriteFileAtomically(dir + "/broken.json", "{").ok());
  EXPECT_FALSE(FindGeorefBeside(dir + "/broken.png").ok());
}

}  // namespace
}  // namespace helimap::geomatch
