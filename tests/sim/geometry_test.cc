// Cameras, geodesy, terrain ray casting and the rendered-geometry check: known 3D points (painted
// markers, rock tops, crater centres) project to the pixels the renderer shows them at.
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "sim/camera.h"
#include "sim/geodesy.h"
#include "sim/noise.h"
#include "sim/render.h"
#include "sim/scenario.h"
#include "sim/terrain.h"

namespace helimap::sim {
namespace {

CameraModel DistortedCamera() {
  CameraModel c{400, 300, 320.0, 318.0, 201.3, 148.7, -0.12, 0.03, 0.001, -0.0015};
  return c;
}

TEST(SimCamera, DefaultsAndPresetsPassCheck) {
  EXPECT_TRUE(CameraModel().Check().ok());
  EXPECT_TRUE(DistortedCamera().Check().ok());
  EXPECT_TRUE(Terrain::Options().Check().ok());
  EXPECT_TRUE(RenderOptions().Check().ok());
  EXPECT_TRUE(SunAngles().Check().ok());
  EXPECT_TRUE(SurveyOptions().Check().ok());
  EXPECT_TRUE(RoverOptions().Check().ok());
  CameraModel bad;
  bad.fx = 0;
  EXPECT_FALSE(bad.Check().ok());
  bad = CameraModel();
  bad.k1 = -3.0;
  EXPECT_FALSE(bad.Check().ok());
}

TEST(SimCamera, ProjectUnprojectRoundTripWithDistortion) {
  const CameraModel cam = DistortedCamera();
  for (double v = 0.5; v < cam.height; v += 37.3) {
    for (double u = 0.5; u < cam.width; u += 41.7) {
      const Eigen::Vector3d ray = cam.UnprojectToRay({u, v});
      Eigen::Vector2d back;
      ASSERT_TRUE(cam.ProjectCam(ray * 3.7, &back));
      EXPECT_NEAR(back.x(), u, 1e-6);
      EXPECT_NEAR(back.y(), v, 1e-6);
    }
  }
}

TEST(SimCamera, JsonRoundTripAndErrors) {
  const CameraModel cam = DistortedCamera();
  auto back = CameraModel::FromJson(cam.ToJson(), "cameras.json");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->width, cam.width);
  EXPECT_DOUBLE_EQ(back->k2, cam.k2);
  EXPECT_DOUBLE_EQ(back->p2, cam.p2);
  auto bad = CameraModel::FromJson("{\"model\":\"OPENCV\",\"width\":4}", "x/cameras.json");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("x/cameras.json"), std::string::npos);
  EXPECT_FALSE(CameraModel::FromJson("not json", "c.json").ok());
  EXPECT_FALSE(
      CameraModel::FromJson("{\"model\":\"PINHOLE\",\"width\":4,\"height\":4,\"params\":[1,1,1,1]}",
                            "c.json")
          .ok());
}

TEST(SimCamera, PoseCentreAndLookRotation) {
  const Eigen::Vector3d centre(1.0, 2.0, 5.0);
  const Pose p = Pose::FromCentreAndRotation(
      centre, LookRotation(-Eigen::Vector3d::UnitZ(), Eigen::Vector3d::UnitY()));
  EXPECT_NEAR((p.Centre() - centre).norm(), 0.0, 1e-12);
  EXPECT_NEAR((p.Axis(2) - Eigen::Vector3d(0, 0, -1)).norm(), 0.0, 1e-12);  // looks down
  EXPECT_NEAR((p.Axis(1) - Eigen::Vector3d(0, -1, 0)).norm(), 0.0, 1e-12);  // image up = north
  EXPECT_NEAR((p.Axis(0) - Eigen::Vector3d(1, 0, 0)).norm(), 0.0, 1e-12);   // x = east
  EXPECT_GE(p.q.w(), 0.0);
}

TEST(SimGeodesy, RoundTripsOnEarthAndMars) {
  for (const Ellipsoid& e : {Ellipsoid::Wgs84(), Ellipsoid::Mars2000()}) {
    GeoOrigin o;
    o.ellipsoid = e;
    o.lat_deg = 18.44;
    o.lon_deg = 77.45;
    o.alt_m = -2500;
    const Eigen::Vector3d w(123.4, -56.7, 8.9);
    double lat, lon, alt;
    WorldToGeodetic(o, w, &lat, &lon, &alt);
    EXPECT_NEAR((GeodeticToWorld(o, lat, lon, alt) - w).norm(), 0.0, 1e-6) << e.name;
    // 1 km north is 1 km / M of latitude, M = a (1 - e^2) / (1 - e^2 sin^2 lat)^1.5 the meridional
    // radius of curvature (about 1/111 km per degree on Earth, 1/59 km on Mars).
    WorldToGeodetic(o, Eigen::Vector3d(0, 1000, 0), &lat, &lon, &alt);
    const double e2 = e.f * (2 - e.f), s = std::sin(o.lat_deg * 3.14159265358979 / 180.0);
    const double m = e.a_m * (1 - e2) / std::pow(1 - e2 * s * s, 1.5);
    const double expected_deg = 1000.0 / (m * 3.14159265358979 / 180.0);
    EXPECT_NEAR(lat - o.lat_deg, expected_deg, 1e-3 * expected_deg) << e.name;
  }
}

Terrain::Options SmallTerrain(uint64_t seed, TerrainType type = TerrainType::kRich) {
  Terrain::Options o;
  o.type = type;
  o.seed = seed;
  o.width_m = o.height_m = 5.0;
  o.cell_m = 0.01;
  return o;
}

TEST(SimTerrain, DeterministicFromSeed) {
  auto a = Terrain::Generate(SmallTerrain(5));
  auto b = Terrain::Generate(SmallTerrain(5));
  auto c = Terrain::Generate(SmallTerrain(6));
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  double diff_ab = 0, diff_ac = 0;
  for (int j = 0; j < a->ny(); j += 7) {
    for (int i = 0; i < a->nx(); i += 7) {
      diff_ab += std::abs(a->VertexHeight(i, j) - b->VertexHeight(i, j));
      diff_ac += std::abs(a->VertexHeight(i, j) - c->VertexHeight(i, j));
    }
  }
  EXPECT_EQ(diff_ab, 0.0);
  EXPECT_GT(diff_ac, 1.0);
  EXPECT_EQ(a->rocks().size(), b->rocks().size());
}

TEST(SimTerrain, TypesDifferInRockCount) {
  auto rich = Terrain::Generate(SmallTerrain(3, TerrainType::kRich));
  auto poor = Terrain::Generate(SmallTerrain(3, TerrainType::kPoor));
  auto rep = Terrain::Generate(SmallTerrain(3, TerrainType::kRepetitive));
  ASSERT_TRUE(rich.ok() && poor.ok() && rep.ok());
  EXPECT_GT(rich->rocks().size(), 10 * poor->rocks().size());
  // Repetitive rocks are all about the same size.
  double rmin = 1e9, rmax = 0;
  for (const Rock& r : rep->rocks()) {
    rmin = std::min(rmin, r.radius_m);
    rmax = std::max(rmax, r.radius_m);
  }
  EXPECT_GT(rep->rocks().size(), 20u);
  EXPECT_LT(rmax / rmin, 1.3);
  auto bad = SmallTerrain(1);
  bad.cell_m = 0;
  EXPECT_FALSE(Terrain::Generate(bad).ok());
}

TEST(SimTerrain, RayHitsLieOnTheSurfaceAndNothingIsSkipped) {
  auto t = Terrain::Generate(SmallTerrain(9));
  ASSERT_TRUE(t.ok());
  Rng rng(42);
  int hits = 0;
  for (int k = 0; k < 2000; ++k) {
    const Eigen::Vector3d o(rng.Uniform(0.5, 4.5), rng.Uniform(0.5, 4.5), rng.Uniform(0.5, 3.0));
    const Eigen::Vector3d d =
        Eigen::Vector3d(rng.Uniform(-1, 1), rng.Uniform(-1, 1), rng.Uniform(-1.0, -0.1))
            .normalized();
    double th = 0;
    ASSERT_TRUE(t->Intersect(o, d, 0.0, 100.0, &th));
    const Eigen::Vector3d p = o + th * d;
    EXPECT_NEAR(p.z(), t->HeightAt(p.x(), p.y()), 1e-5);
    // Brute-force march at 2 mm: the ray must stay above ground before the reported hit.
    for (double s = 0.0; s < th - 0.004; s += 0.002) {
      const Eigen::Vector3d q = o + s * d;
      ASSERT_GT(q.z(), t->HeightAt(q.x(), q.y()) - 1e-6)
          << "ray " << k << " skipped a hit at " << s;
    }
    ++hits;
  }
  EXPECT_EQ(hits, 2000);
}

// The verified-geometry check of the issue, on the rendered image itself: painted markers'
// centroids in a rendered, distorted image are where the camera model projects the markers'
// centres.
TEST(SimRender, MarkerCentroidsMatchProjectionWithinAPixel) {
  Terrain::Options to = SmallTerrain(11, TerrainType::kPoor);
  to.rock_density_scale = 0.0;
  for (int k = 0; k < 5; ++k) to.markers.push_back({1.4 + 0.55 * k, 1.6 + 0.45 * k, 0.05});
  auto t = Terrain::Generate(to);
  ASSERT_TRUE(t.ok());
  const ShadowMap shadow = ShadowMap::Compute(*t, SunAngles{120.0, 50.0});
  const CameraModel cam = DistortedCamera();
  RenderOptions ro;
  ro.samples_per_axis = 2;
  ro.noise_sigma_dn = 0.0;
  std::vector<Pose> poses = {
      Pose::FromCentreAndRotation({2.5, 2.5, 3.2}, LookRotation({0.05, 0.02, -1.0}, {0.3, 1.0, 0})),
      RoverCameraPose(1.6, 1.2, t->HeightAt(1.6, 1.2), 0.75, 1.2, 40.0)};
  int checked = 0;
  for (const Pose& pose : poses) {
    const cv::Mat img = RenderPerspective(*t, shadow, cam, pose, ro, 0).image;
    cv::Mat gray;
    cv::cvtColor(img, gray, cv::COLOR_BGR2GRAY);
    for (const Marker& m : t->markers()) {
      Eigen::Vector2d px;
      const Eigen::Vector3d centre(m.x_m, m.y_m, t->HeightAt(m.x_m, m.y_m));
      if (!ProjectWorld(cam, pose, centre, &px)) continue;
      if (px.x() < 25 || px.y() < 25 || px.x() > cam.width - 25 || px.y() > cam.height - 25)
        continue;
      // Centroid of bright pixels (weighted by brightness above the ground level) in a window.
      double sw = 0, su = 0, sv = 0;
      for (int v = static_cast<int>(px.y()) - 22; v <= static_cast<int>(px.y()) + 22; ++v) {
        for (int u = static_cast<int>(px.x()) - 22; u <= static_cast<int>(px.x()) + 22; ++u) {
          const double w = std::max(0.0, gray.at<uint8_t>(v, u) - 200.0);
          sw += w;
          su += w * (u + 0.5);  // COLMAP convention: pixel u's centre is u + 0.5.
          sv += w * (v + 0.5);
        }
      }
      ASSERT_GT(sw, 0.0) << "marker not visible";
      EXPECT_NEAR(su / sw, px.x(), 1.0);
      EXPECT_NEAR(sv / sw, px.y(), 1.0);
      ++checked;
    }
  }
  EXPECT_GE(checked, 5);
}

// Rock tops and crater centres: the pixel they project to shows (ray-casts to) that very point,
// within the pixel's ground footprint, whenever the point is not hidden.
TEST(SimRender, RockTopsAndCraterCentresProjectToTheirPixels) {
  Terrain::Options to = SmallTerrain(21);
  to.crater_density_scale = 20.0;
  auto t = Terrain::Generate(to);
  ASSERT_TRUE(t.ok());
  ASSERT_GT(t->craters().size(), 0u);
  const ShadowMap shadow = ShadowMap::Compute(*t, SunAngles{});
  const CameraModel cam = DistortedCamera();
  RenderOptions ro;
  ro.want_world_points = true;
  const Pose pose =
      Pose::FromCentreAndRotation({2.5, 2.5, 3.0}, LookRotation({0, 0, -1.0}, {0, 1.0, 0}));
  const RenderResult r = RenderPerspective(*t, shadow, cam, pose, ro, 0);
  std::vector<Eigen::Vector3d> points;
  for (const Rock& k : t->rocks()) points.emplace_back(k.x_m, k.y_m, k.top_z_m);
  for (const Crater& c : t->craters()) points.emplace_back(c.x_m, c.y_m, c.floor_z_m);
  int checked = 0;
  for (const Eigen::Vector3d& x : points) {
    Eigen::Vector2d px;
    if (!ProjectWorld(cam, pose, x, &px)) continue;
    if (px.x() < 1 || px.y() < 1 || px.x() >= cam.width - 1 || px.y() >= cam.height - 1) continue;
    // The pixel whose centre is nearest to the projection; its centre ray is < 0.71 px away.
    const int u = static_cast<int>(std::floor(px.x())), v = static_cast<int>(std::floor(px.y()));
    const cv::Vec3f w = r.world_points.at<cv::Vec3f>(v, u);
    const double dist = (pose.Centre() - x).norm();
    const double footprint = dist / cam.fx;
    const Eigen::Vector3d hit(w[0], w[1], w[2]);
    if ((hit - pose.Centre()).norm() < dist - 0.02) continue;  // Hidden behind something closer.
    EXPECT_LT((hit - x).head<2>().norm(), 1.5 * footprint + 0.003) << "point " << x.transpose();
    ++checked;
  }
  EXPECT_GT(checked, 50);
}

TEST(SimRender, ShadowsDarkenAndRenderingIsDeterministic) {
  Terrain::Options to = SmallTerrain(4);
  to.width_m = to.height_m = 3.0;
  auto t = Terrain::Generate(to);
  ASSERT_TRUE(t.ok());
  const ShadowMap low = ShadowMap::Compute(*t, SunAngles{80.0, 20.0});
  const ShadowMap high = ShadowMap::Compute(*t, SunAngles{80.0, 85.0});
  double shadowed_low = 0, shadowed_high = 0;
  for (double y = 0.5; y < 2.5; y += 0.01) {
    for (double x = 0.5; x < 2.5; x += 0.01) {
      shadowed_low += low.At(x, y) < 0.5;
      shadowed_high += high.At(x, y) < 0.5;
    }
  }
  EXPECT_GT(shadowed_low, 3 * shadowed_high + 100);
  CameraModel cam{160, 120, 130, 130, 80, 60, 0, 0, 0, 0};
  const Pose pose = RoverCameraPose(1.0, 1.0, t->HeightAt(1, 1), 0.7, 1.2, 45.0);
  const cv::Mat a = RenderPerspective(*t, low, cam, pose, RenderOptions(), 3).image;
  const cv::Mat b = RenderPerspective(*t, low, cam, pose, RenderOptions(), 3).image;
  const cv::Mat c = RenderPerspective(*t, low, cam, pose, RenderOptions(), 4).image;
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a, c, cv::NORM_L1), 0.0);  // Sensor noise differs per frame seed.
}

}  // namespace
}  // namespace helimap::sim
