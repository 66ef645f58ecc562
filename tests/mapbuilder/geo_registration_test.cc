#include "mapbuilder/geo_registration.h"

#include <gtest/gtest.h>

#include <random>

namespace helimap::geo {
namespace {

TEST(GeoRegistration, DefaultOptionsPassCheck) {
  EXPECT_TRUE(Sim3RobustOptions().Check().ok());
  EXPECT_TRUE(Ellipsoid::Wgs84().Check().ok());
  EXPECT_TRUE(Ellipsoid::Mars().Check().ok());
  Sim3RobustOptions bad;
  bad.inlier_threshold_m = 0;
  EXPECT_FALSE(bad.Check().ok());
}

TEST(GeoRegistration, EllipsoidByName) {
  EXPECT_NEAR(Ellipsoid::FromName("MARS")->a_m, 3396190.0, 1e-6);
  EXPECT_NEAR(Ellipsoid::FromName("wgs84")->f, 1.0 / 298.257223563, 1e-15);
  EXPECT_FALSE(Ellipsoid::FromName("venus").ok());
}

TEST(GeoRegistration, EnuRoundTripAndKnownOffsets) {
  for (const Ellipsoid& e : {Ellipsoid::Wgs84(), Ellipsoid::Mars()}) {
    auto c = EnuConverter::Create(e, {30.17, -98.09, 300.0});
    ASSERT_TRUE(c.ok());
    EXPECT_LT(c->ToEnu({30.17, -98.09, 300.0}).norm(), 1e-6);
    const Geodetic p{30.171, -98.089, 350.0};
    const Eigen::Vector3d enu = c->ToEnu(p);
    EXPECT_GT(enu.x(), 0.0);  // East of the origin.
    EXPECT_GT(enu.y(), 0.0);  // North.
    EXPECT_NEAR(enu.z(), 50.0, 0.5);
    const Geodetic back = c->FromEnu(enu);
    EXPECT_NEAR(back.lat_deg, p.lat_deg, 1e-10);
    EXPECT_NEAR(back.lon_deg, p.lon_deg, 1e-10);
    EXPECT_NEAR(back.alt_m, p.alt_m, 1e-6);
  }
  // 0.001 deg of latitude at the equator is the meridian radius a (1 - e^2) times 1e-3 * pi / 180:
  // 110.574 m on WGS84, 58.579 m on the Mars ellipsoid.
  auto earth = EnuConverter::Create(Ellipsoid::Wgs84(), {0, 0, 0});
  auto mars = EnuConverter::Create(Ellipsoid::Mars(), {0, 0, 0});
  EXPECT_NEAR(earth->ToEnu({0.001, 0, 0}).y(), 110.574, 0.01);
  EXPECT_NEAR(mars->ToEnu({0.001, 0, 0}).y(), 58.579, 0.01);
  EXPECT_FALSE(EnuConverter::Create(Ellipsoid::Wgs84(), {95, 0, 0}).ok());
}

Sim3 TrueSim3() {
  Sim3 s;
  s.scale = 3.7;
  s.rotation =
      Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.2, -0.5, 1).normalized()));
  s.translation = Eigen::Vector3d(100, -40, 12);
  return s;
}

std::vector<Eigen::Vector3d> Grid(int n) {
  std::vector<Eigen::Vector3d> v;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-10, 10);
  for (int i = 0; i < n; ++i) v.push_back({u(rng), u(rng), 0.3 * u(rng)});
  return v;
}

TEST(GeoRegistration, UmeyamaRecoversExactSimilarity) {
  const Sim3 t = TrueSim3();
  const auto src = Grid(20);
  std::vector<Eigen::Vector3d> dst;
  for (const auto& p : src) dst.push_back(t.Apply(p));
  auto est = EstimateSim3Umeyama(src, dst);
  ASSERT_TRUE(est.ok());
  EXPECT_NEAR(est->scale, t.scale, 1e-9);
  EXPECT_LT(est->rotation.angularDistance(t.rotation), 1e-9);
  EXPECT_LT((est->translation - t.translation).norm(), 1e-7);
  // Inverse and composition.
  const Sim3 id = *est * est->Inverse();
  EXPECT_NEAR(id.scale, 1.0, 1e-12);
  EXPECT_LT((id.Apply({1, 2, 3}) - Eigen::Vector3d(1, 2, 3)).norm(), 1e-9);
}

TEST(GeoRegistration, CollinearIsRejected) {
  std::vector<Eigen::Vector3d> line;
  for (int i = 0; i < 10; ++i) line.push_back({1.0 * i, 2.0 * i, 0});
  EXPECT_EQ(EstimateSim3Umeyama(line, line).status().code(), StatusCode::kFailedPrecondition);
  EXPECT_FALSE(EstimateSim3Robust(line, line, Sim3RobustOptions()).ok());
  EXPECT_FALSE(EstimateSim3Robust({{0, 0, 0}}, {{0, 0, 0}}, Sim3RobustOptions()).ok());
}

TEST(GeoRegistration, RobustFitIgnoresOutliersAndAveragesNoise) {
  const Sim3 t = TrueSim3();
  const auto src = Grid(60);
  std::vector<Eigen::Vector3d> dst;
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 1.0);  // 1 m GPS noise per axis.
  for (size_t i = 0; i < src.size(); ++i) {
    Eigen::Vector3d d = t.Apply(src[i]) + Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    if (i % 6 == 0) d += Eigen::Vector3d(80, -60, 30);  // Wild fixes.
    dst.push_back(d);
  }
  Sim3RobustOptions o;
  o.inlier_threshold_m = 5.0;
  auto fit = EstimateSim3Robust(src, dst, o);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  EXPECT_NEAR(fit->dst_from_src.scale, t.scale, 0.05);
  EXPECT_LT(fit->dst_from_src.rotation.angularDistance(t.rotation), 0.02);
  EXPECT_EQ(fit->num_inliers, 50);
  for (size_t i = 0; i < src.size(); ++i) EXPECT_EQ(fit->inliers[i], i % 6 != 0) << i;
  EXPECT_GT(fit->rms_inliers_m, 1.0);  // ~sqrt(3) m of noise per point.
  EXPECT_LT(fit->rms_inliers_m, 2.5);
  // Plain least squares on everything would be pulled by the outliers.
  auto ls = EstimateSim3Umeyama(src, dst);
  ASSERT_TRUE(ls.ok());
  EXPECT_GT((ls->translation - t.translation).norm(),
            (fit->dst_from_src.translation - t.translation).norm());
}

TEST(GeoRegistration, TransformPoseKeepsProjection) {
  const Sim3 t = TrueSim3();
  Eigen::Quaterniond q(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()));
  Eigen::Vector3d tv(0.5, -1, 4);
  const Eigen::Vector3d x(1, 2, 0.5);
  const Eigen::Vector3d cam = q * x + tv;
  t.TransformPose(&q, &tv);
  const Eigen::Vector3d cam2 = q * t.Apply(x) + tv;
  // Same viewing ray, depth scaled by s.
  EXPECT_LT((cam2 - t.scale * cam).norm(), 1e-9);
}

TEST(GeoRegistration, GravityAlignmentWithFlyingHeight) {
  // A nadir survey 5 m above flat ground, in a model frame that is rotated and scaled by 0.1.
  Sim3 model_from_world;
  model_from_world.scale = 0.1;
  model_from_world.rotation =
      Eigen::Quaterniond(Eigen::AngleAxisd(2.0, Eigen::Vector3d(1, 1, 0).normalized()));
  model_from_world.translation = Eigen::Vector3d(3, 4, 5);
  std::vector<Eigen::Vector3d> centres, axes, points;
  for (int i = 0; i < 6; ++i) {
    centres.push_back(model_from_world.Apply({2.0 * i, 1.0 * (i % 2), 5.0}));
    axes.push_back(model_from_world.rotation * Eigen::Vector3d(0, 0, -1));
  }
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-2, 12);
  for (int i = 0; i < 200; ++i) points.push_back(model_from_world.Apply({u(rng), u(rng) / 3, 0.0}));
  MetricScaleHint hint;
  hint.kind = MetricScaleHint::Kind::kFlyingHeight;
  hint.value_m = 5.0;
  auto s = GravityAlignAndScale(centres, axes, points, hint);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  for (const auto& c : centres) EXPECT_NEAR(s->Apply(c).z(), 5.0, 1e-6);
  for (const auto& p : points) EXPECT_NEAR(s->Apply(p).z(), 0.0, 1e-6);
  // Distances are metric again.
  EXPECT_NEAR((s->Apply(centres[0]) - s->Apply(centres[2])).norm(), 4.0, 1e-6);
  hint.value_m = -1;
  EXPECT_FALSE(GravityAlignAndScale(centres, axes, points, hint).ok());
}

}  // namespace
}  // namespace helimap::geo

namespace helimap::geo {
namespace {

// Consumer GPS: 1.5 m horizontal noise, altitude off by tens of metres on some fixes.
TEST(GeoRegistration, LevelledFitIgnoresBadAltitudes) {
  Sim3 t;
  t.scale = 12.0;
  t.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(1.1, Eigen::Vector3d::UnitZ()));
  t.translation = Eigen::Vector3d(30, -10, 80);
  // Source: a model whose up is +y (not +z), cameras spread over a plane at varying heights.
  const Eigen::Quaterniond model_from_level(Eigen::AngleAxisd(-M_PI / 2, Eigen::Vector3d::UnitX()));
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-5, 5), h(2, 8);
  std::normal_distribution<double> noise(0.0, 1.5), alt(0.0, 25.0);
  std::vector<Eigen::Vector3d> src, dst;
  for (int i = 0; i < 50; ++i) {
    const Eigen::Vector3d level(u(rng), u(rng), h(rng));
    src.push_back(model_from_level * level);
    Eigen::Vector3d g = t.Apply(level) + Eigen::Vector3d(noise(rng), noise(rng), 0.0);
    if (i % 3 == 0) g.z() += alt(rng);
    dst.push_back(g);
  }
  const Eigen::Vector3d up = model_from_level * Eigen::Vector3d::UnitZ();
  Sim3RobustOptions o;
  o.inlier_threshold_m = 6.0;
  o.vertical_weight = 0.2;
  auto fit = EstimateSim3Robust(src, dst, o, &up);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  double worst = 0;
  for (size_t i = 0; i < src.size(); ++i) {
    const Eigen::Vector3d truth = t.Apply(model_from_level.conjugate() * src[i]);
    worst = std::max(worst, (fit->dst_from_src.Apply(src[i]) - truth).head<2>().norm());
  }
  EXPECT_LT(worst, 2.0);  // Horizontal positions within the noise.
  EXPECT_LT(fit->rms_horizontal_m, 2.5);
  EXPECT_GT(fit->rms_vertical_m, 5.0);  // The bad altitudes stay as residuals.
  EXPECT_NEAR(fit->dst_from_src.scale, 12.0, 0.3);
  // The plain 3-D fit is tilted by the altitude errors.
  auto plain = EstimateSim3Robust(src, dst, Sim3RobustOptions());
  ASSERT_TRUE(plain.ok());
  EXPECT_GT(plain->rms_horizontal_m, fit->rms_horizontal_m);
}

}  // namespace
}  // namespace helimap::geo
