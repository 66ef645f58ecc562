// The orbital check on what a user has (issue 8): the map's top-down view is the tiler's
// orthomosaic (tiler/orthomosaic.h) rendered from the simulated aerial stills and the package's
// poses over a DEM of its landmarks. The undrifted package's mosaic passes without refinement;
// for a package whose northern segment (poses and landmarks) carries 3 degrees + 2 % + 1 m of
// drift, the mosaic is made from the drifted poses (so it shows the drift, seams and all), the
// fully drifted regions fail, and the check removes at least 80 % of the drift over every
// landmark and every camera of the segment.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <set>

#include "base/logging.h"
#include "geomatch/orbital_check.h"
#include "sim/noise.h"
#include "tests/geomatch/sim_map.h"
#include "tiler/elevation.h"
#include "tiler/orthomosaic.h"

namespace helimap::geomatch {
namespace {

// The tiler's orthomosaic of `package` from the stills in `dir`, at 1.25 cm/px.
Expected<MapOrthophoto> Mosaic(const featuredb::MapPackage& package, const std::string& dir) {
  HELIMAP_ASSIGN_OR_RETURN(featuredb::ElevationModel dem,
                           tiler::BuildElevationModel(package.landmarks, {}));
  tiler::OrthoOptions oo;
  oo.gsd_m = 0.0125;
  HELIMAP_ASSIGN_OR_RETURN(tiler::Orthomosaic mosaic,
                           tiler::BuildOrthomosaic(package, dem, dir, oo));
  MapOrthophoto out;
  out.bgr = mosaic.bgr;
  out.alpha = mosaic.alpha;
  out.map_from_pixel = mosaic.map_from_pixel();
  return out;
}

TEST(OrbitalMosaic, TilerMosaicOfDriftedPackageIsCheckedAndCorrected) {
  SetMinLogLevel(LogLevel::kWarning);
  auto m = testing::MakeSimMap(1, 0.05, 0.04, 0.5, 0.5, 6.5, 6.5);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  const std::string dir = ::testing::TempDir() + "/geomatch_mosaic_" + std::to_string(getpid());
  std::filesystem::create_directories(dir);
  const sim::Scene& scene = m->flight.scene;
  for (const sim::TimedPose& tp : scene.survey.stills) {
    const sim::RenderResult r = sim::RenderPerspective(
        *scene.terrain, *scene.aerial_shadow, scene.options.aerial_camera, tp.cam_from_world,
        scene.options.render, sim::Hash3(scene.options.seed, 0xAE, tp.index));
    ASSERT_TRUE(cv::imwrite(dir + "/" + tp.name, r.image));
  }
  OrbitalCheckOptions o;
  o.roi_width_m = o.roi_height_m = 3.0;
  o.piecewise = true;  // Segment drift: a non-rigid correction (off by default since issue 14).

  // Undrifted: every region passes, nothing moves.
  const featuredb::MapPackage truth = m->package;
  {
    auto ortho = Mosaic(truth, dir);
    ASSERT_TRUE(ortho.ok()) << ortho.status().ToString();
    featuredb::MapPackage p = truth;
    auto r = CheckOrbital(&p, m->flight.orbital, m->flight.georef, o, &*ortho);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->num_scored, 4) << FormatReport(*r);
    EXPECT_EQ(r->num_passed, 4) << FormatReport(*r);
    EXPECT_EQ(r->num_refined + r->num_propagated, 0) << FormatReport(*r);
    EXPECT_TRUE(p == truth);
  }

  // Drifted segment: poses and landmarks north of y = 3.5 m; the mosaic is re-made from them.
  const testing::SegmentDrift drift = testing::MakeSegmentDrift(0.5, 3.5, 3.0, 1.02, 1.0, 0.0);
  const std::vector<int> lms = testing::InjectSegmentDrift(drift, &*m);
  std::vector<int> imgs;
  for (size_t i = 0; i < truth.images.size(); ++i) {
    if (testing::ImageCentreXy(truth.images[i]).y() >= drift.y_split_m)
      imgs.push_back(static_cast<int>(i));
  }
  ASSERT_GE(imgs.size(), 8u);
  const featuredb::MapPackage drifted = m->package;
  auto ortho = Mosaic(drifted, dir);
  ASSERT_TRUE(ortho.ok()) << ortho.status().ToString();
  featuredb::MapPackage p = drifted;
  auto plan = PlanRegions(p, o);
  ASSERT_TRUE(plan.ok());
  auto r = CheckOrbital(&p, m->flight.orbital, m->flight.georef, o, &*ortho);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const std::string text = FormatReport(*r);
  const std::set<int> drifted_set(lms.begin(), lms.end());
  int full = 0;
  for (const RegionReport& rr : r->regions) {
    const int cell = rr.row * plan->cols + rr.col;
    int n = 0;
    for (int i : plan->landmarks[cell]) n += drifted_set.count(i) ? 1 : 0;
    if (n != static_cast<int>(plan->landmarks[cell].size()) || n < 3000 || !rr.scored) continue;
    ++full;
    EXPECT_LT(rr.score_before, o.pass_threshold) << "region " << rr.order << "\n" << text;
    EXPECT_TRUE(rr.refined) << "region " << rr.order << "\n" << text;
  }
  EXPECT_GE(full, 2) << text;
  const testing::DriftRemoval removed = testing::MeasureDriftRemoval(truth, drifted, p, lms, imgs);
  EXPECT_GT(removed.mean_drift_m, 0.9);  // About 1 m of drift.
  EXPECT_GE(removed.landmarks, 0.8) << "landmarks: " << 100 * removed.landmarks << " % removed\n"
                                    << text;
  EXPECT_GE(removed.cameras, 0.8) << "cameras: " << 100 * removed.cameras << " % removed\n" << text;
  std::printf("tiler mosaic: segment drift removed %.1f %% (landmarks), %.1f %% (cameras)\n%s",
              100 * removed.landmarks, 100 * removed.cameras, text.c_str());
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace helimap::geomatch
