// Issue 5's real-data accuracy, in a test: `BuildMap` (the `mapbuilder build` defaults) on the 75
// Caliterra drone photographs in ../shared/datasets/caliterra (skipped, saying so, when the data
// set is absent). At least 73 registered, mean reprojection error below 1 px, the map
// geo-registered from the EXIF GPS, and the GPS residuals reported. The residual bound is the
// receiver's: this camera's GPS is ~15 m RMS away from any rigid trajectory (stock COLMAP's own
// reconstruction under the same fit: 15.1 m; docs/mapbuilder.md "Caliterra: the GPS, not the
// reconstruction, is off"), so the test asserts that the registration lands within that noise,
// not the "few metres" the data cannot give. ~3 min on 2 cores (COLMAP's mapper dominates).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "featuredb/package_reader.h"
#include "mapbuilder/pipeline.h"
#include "tests/skip_or_fail.h"

namespace helimap::mapbuilder {
namespace {
namespace fs = std::filesystem;

TEST(Caliterra, SeventyFivePhotosGiveAGeoRegisteredMap) {
  const std::string images = "../shared/datasets/caliterra/images";
  if (!fs::is_directory(images)) {
    HELIMAP_SKIP_OR_FAIL("the Caliterra data set is not at " + images +
                         " (relative to the repo root)");
  }
  if (std::system("colmap help > /dev/null 2>&1") != 0)
    HELIMAP_SKIP_OR_FAIL("colmap not installed");
  const std::string dir =
      (fs::temp_directory_path() / ("helimap_mb_caliterra_" + std::to_string(::getpid()))).string();
  fs::remove_all(dir);
  BuildOptions o = DefaultBuildOptions();
  o.images_dir = images;
  o.out_package = dir + "/caliterra.hmap";
  o.work_dir = dir + "/work";
  auto r = BuildMap(o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  std::printf(
      "caliterra: %d/%d registered (%zu skipped), reprojection %.3f px, %lld landmarks, track "
      "%.2f, georef %s, GPS RMS horizontal %.2f m, vertical %.2f m, inliers %d\n",
      r->num_registered, r->num_used_images, r->skipped.size(), r->mean_reprojection_error_px,
      r->num_landmarks, r->mean_track_length, r->georef_method.c_str(), r->gps_rms_horizontal_m,
      r->gps_rms_vertical_m, r->gps_inliers);
  EXPECT_EQ(r->num_used_images, 75);
  EXPECT_TRUE(r->skipped.empty());
  EXPECT_GE(r->num_registered, 73);
  EXPECT_LT(r->mean_reprojection_error_px, 1.0);
  EXPECT_GT(r->num_landmarks, 10000);
  EXPECT_TRUE(r->geo_registered);
  EXPECT_EQ(r->georef_method, "gps-sim3");
  // Measured 16.8 m (robust levelled fit; least squares 15.0 m, COLMAP's model 15.1 m): within
  // the receiver's noise; a wrong scale, rotation or GPS parse would be off by tens to hundreds.
  // (Only ~12 fixes lie within the 10 m inlier distance at this noise; the Huber refinement uses
  // all of them, so the count is reported, not asserted.)
  EXPECT_LT(r->gps_rms_horizontal_m, 22.0);

  // The package is complete and geo-referenced.
  auto reader = featuredb::PackageReader::Open(o.out_package);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  EXPECT_EQ(static_cast<int>(reader->num_images()), r->num_registered);
  const featuredb::GeoFrame& geo = reader->geo_frame();
  EXPECT_TRUE(geo.has_geo);
  // Dripping Springs, Texas: 30 deg 10' N, 98 deg 05' W (the photos' EXIF).
  EXPECT_NEAR(geo.origin_lat_deg, 30.17, 0.01);
  EXPECT_NEAR(geo.origin_lon_deg, -98.09, 0.01);
  if (!std::getenv("HELIMAP_KEEP_TEST_OUTPUT")) fs::remove_all(dir);
}

}  // namespace
}  // namespace helimap::mapbuilder
