// The orbital check never makes a map worse (issue 14 item 1), on oracle maps of 10 simulated
// scenes (small and yard presets; rich, poor and repetitive terrain; several seeds), each with
// two errors the check meets on real maps: a GPS-registration-like similarity of the whole map
// (scale 0.94, 4 degrees, 0.3 m; the map stays rigid, only its frame is off) and a drifted
// segment (north of the middle: 3 degrees, 2 %, 1 m; the map is no longer rigid). Measured: the
// aerial cameras' RMS distance to the truth after the best 3-D similarity (sim::AlignMapToTruth's
// figure) must never grow, whether or not any region passes; the report's verdict must agree
// with its regions, and every region counted as passed must score >= the threshold. The real
// chain (mapbuilder maps) is bench/geomatch/orbital_noharm (docs/geomatch.md).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <string>

#include "base/logging.h"
#include "geomatch/orbital_check.h"
#include "tests/geomatch/sim_map.h"

namespace helimap::geomatch {
namespace {

// RMS distance of the camera centres of `map` to those of `truth` after the best 3-D similarity
// (Umeyama), metres.
double CameraRmsAfterSimilarity(const featuredb::MapPackage& truth,
                                const featuredb::MapPackage& map) {
  const int n = static_cast<int>(truth.images.size());
  Eigen::Matrix3Xd src(3, n), dst(3, n);
  for (int i = 0; i < n; ++i) {
    const std::array<double, 3> a = featuredb::CameraCentre(map.images[i]);
    const std::array<double, 3> b = featuredb::CameraCentre(truth.images[i]);
    src.col(i) = Eigen::Vector3d(a[0], a[1], a[2]);
    dst.col(i) = Eigen::Vector3d(b[0], b[1], b[2]);
  }
  const Eigen::Matrix4d t = Eigen::umeyama(src, dst, true);
  const Eigen::Matrix3Xd moved =
      (t.topLeftCorner<3, 3>() * src).colwise() + t.topRightCorner<3, 1>();
  return std::sqrt((moved - dst).colwise().squaredNorm().mean());
}

struct Scene {
  std::string preset;
  sim::TerrainType terrain;
  uint64_t seed;
};

std::string Name(const Scene& s) {
  const char* t = s.terrain == sim::TerrainType::kRich   ? "rich"
                  : s.terrain == sim::TerrainType::kPoor ? "poor"
                                                         : "repetitive";
  return s.preset + "/" + t + "/" + std::to_string(s.seed);
}

class OrbitalNoHarm : public ::testing::TestWithParam<Scene> {};

TEST_P(OrbitalNoHarm, CamerasNeverFartherFromTheTruth) {
  SetMinLogLevel(LogLevel::kWarning);
  const Scene& scene = GetParam();
  const bool yard = scene.preset == "yard";
  testing::SimFlightOptions fo;
  fo.preset = scene.preset;
  fo.terrain = scene.terrain;
  fo.seed = scene.seed;
  fo.orbital_gsd_m = yard ? 0.1 : 0.08;  // The presets' orbital images.
  // Landmarks over the survey area (small: 2..6 m, yard: 2..20 m) and a little beyond.
  const double lo = yard ? 1.5 : 1.0, hi = yard ? 20.5 : 7.0;
  auto base = testing::MakeSimMap(fo, yard ? 0.1 : 0.05, lo, lo, hi, hi, yard ? 0.02 : 0.01);
  ASSERT_TRUE(base.ok()) << base.status().ToString();
  const featuredb::MapPackage truth = base->package;
  const MapOrthophoto truth_ortho = base->ortho;  // InjectSegmentDrift() replaces the images.
  const double mid = 0.5 * (lo + hi);
  struct Case {
    const char* name;
    testing::SegmentDrift drift;
  };
  testing::SegmentDrift gps;  // The whole map: a split below every point.
  gps.y_split_m = -1e9;
  gps.drift.scale = 0.94;
  gps.drift.angle_rad = 4.0 * M_PI / 180.0;
  gps.drift.t = Eigen::Vector2d(0.3, -0.2) + Eigen::Vector2d(mid, mid) -
                gps.drift.scale * (gps.drift.Rotation() * Eigen::Vector2d(mid, mid));
  const Case cases[] = {{"gps", gps},
                        {"segment", testing::MakeSegmentDrift(lo, mid, 3.0, 1.02, 1.0, 0.0)}};
  OrbitalCheckOptions o;  // The CLI's defaults: regions of the images' footprint.
  for (const Case& c : cases) {
    SCOPED_TRACE(Name(scene) + " " + c.name);
    testing::SimMap& m = *base;
    m.package = truth;
    m.ortho = truth_ortho;
    testing::InjectSegmentDrift(c.drift, &m);
    featuredb::MapPackage p = m.package;
    auto r = CheckOrbital(&p, m.flight.orbital, m.flight.georef, o, &m.ortho);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    const std::string text = FormatReport(*r);
    const double before = CameraRmsAfterSimilarity(truth, m.package);
    const double after = CameraRmsAfterSimilarity(truth, p);
    std::printf(
        "%-18s %-8s scored %2d passed %2d->%2d refined %d propagated %d  %-10s rms %.4f -> "
        "%.4f m\n",
        Name(scene).c_str(), c.name, r->num_scored, r->num_passed_before, r->num_passed,
        r->num_refined, r->num_propagated,
        r->verdict == MapVerdict::kPassed ? "passed" : "unverified", before, after);
    // 0.1 mm: a rigid map moved as a whole differs from the truth by rounding only.
    EXPECT_LE(after, before + 1e-4) << text;
    // The verdict and the counts say what the regions say.
    int passed = 0, scored = 0;
    for (const RegionReport& rr : r->regions) {
      if (!rr.scored) continue;
      ++scored;
      if (rr.passed) {
        ++passed;
        EXPECT_GE(rr.score_after, o.pass_threshold) << text;
      }
      if (rr.refined) {
        EXPECT_GE(rr.score_icp, o.pass_threshold) << text;
      }
    }
    EXPECT_EQ(scored, r->num_scored);
    EXPECT_EQ(passed, r->num_passed);
    EXPECT_EQ(r->verdict == MapVerdict::kPassed, scored > 0 && passed == scored) << text;
    EXPECT_EQ(r->corrected, !(p == m.package)) << text;
  }
}

INSTANTIATE_TEST_SUITE_P(Scenes, OrbitalNoHarm,
                         ::testing::Values(Scene{"small", sim::TerrainType::kRich, 1},
                                           Scene{"small", sim::TerrainType::kRich, 2},
                                           Scene{"small", sim::TerrainType::kRich, 3},
                                           Scene{"small", sim::TerrainType::kPoor, 1},
                                           Scene{"small", sim::TerrainType::kPoor, 2},
                                           Scene{"small", sim::TerrainType::kRepetitive, 1},
                                           Scene{"small", sim::TerrainType::kRepetitive, 2},
                                           Scene{"yard", sim::TerrainType::kRich, 1},
                                           Scene{"yard", sim::TerrainType::kPoor, 1},
                                           Scene{"yard", sim::TerrainType::kRepetitive, 1}),
                         [](const ::testing::TestParamInfo<Scene>& info) {
                           std::string n = Name(info.param);
                           for (char& ch : n) ch = ch == '/' ? '_' : ch;
                           return n;
                         });

}  // namespace
}  // namespace helimap::geomatch
