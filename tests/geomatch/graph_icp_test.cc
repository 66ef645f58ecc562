#include <gtest/gtest.h>

#include <random>

#include "geomatch/graph_match.h"
#include "geomatch/icp2d.h"
#include "geomatch/orbital_check.h"

namespace helimap::geomatch {
namespace {

std::vector<Eigen::Vector2d> RandomPoints(int n, unsigned seed, double extent = 100) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, extent);
  std::vector<Eigen::Vector2d> p;
  for (int i = 0; i < n; ++i) p.emplace_back(u(rng), u(rng));
  return p;
}

TEST(GraphMatch, MstOfALineAndASquare) {
  const std::vector<Eigen::Vector2d> line = {{0, 0}, {3, 0}, {1, 0}, {2, 0}};
  const auto t = MinimumSpanningTree(line);
  ASSERT_EQ(t.size(), 3u);
  double total = 0;
  for (const GraphEdge& e : t) total += e.length;
  EXPECT_DOUBLE_EQ(total, 3.0);
  EXPECT_TRUE(MinimumSpanningTree({{1, 1}}).empty());
  const auto pts = RandomPoints(60, 1);
  EXPECT_EQ(MinimumSpanningTree(pts).size(), 59u);
}

TEST(GraphMatch, ThinningDropsTheCrowdedWeakerPoint) {
  const std::vector<Eigen::Vector2d> p = {{0, 0}, {0.1, 0}, {10, 0}, {20, 0}};
  const std::vector<int> kept = ThinByCrowding(p, {1.0, 5.0, 1.0, 1.0}, 3);
  EXPECT_EQ(kept, (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(ThinByCrowding(p, {}, 10).size(), 4u);
}

TEST(GraphMatch, SharedEdgesHighForSameViewLowForShiftedView) {
  const auto a = RandomPoints(80, 2);
  std::vector<Eigen::Vector2d> b = a, shifted = a;
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0, 0.3);
  for (auto& p : b) p += Eigen::Vector2d(noise(rng), noise(rng));
  for (auto& p : shifted) p += Eigen::Vector2d(8, 0);
  EXPECT_GT(MstSimilarity(a, {}, b, {}, 2.0), 0.8);
  EXPECT_LT(MstSimilarity(a, {}, shifted, {}, 2.0), 0.1);
}

TEST(Icp2d, UmeyamaRecoversASimilarityExactly) {
  Similarity2d s;
  s.scale = 1.02;
  s.angle_rad = 0.05;
  s.t = {1.5, -2.0};
  const auto src = RandomPoints(30, 4);
  std::vector<Eigen::Vector2d> dst;
  for (const auto& p : src) dst.push_back(s.Apply(p));
  auto r = UmeyamaSimilarity2d(src, dst, {}, true);
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR(r->scale, 1.02, 1e-12);
  EXPECT_NEAR(r->angle_rad, 0.05, 1e-12);
  EXPECT_NEAR((r->t - s.t).norm(), 0.0, 1e-9);
  EXPECT_FALSE(UmeyamaSimilarity2d({{1, 1}}, {{2, 2}}, {}, true).ok());
  const Similarity2d id = s.Compose(s.Inverse());
  EXPECT_NEAR(id.scale, 1.0, 1e-12);
  EXPECT_NEAR(id.t.norm(), 0.0, 1e-9);
}

TEST(Icp2d, RobustIcpAlignsWithOutliers) {
  Similarity2d s;
  s.scale = 1.01;
  s.angle_rad = 0.03;
  s.t = {1.2, 0.8};
  const auto src = RandomPoints(150, 5, 200);
  std::vector<Eigen::Vector2d> dst;
  for (const auto& p : src) dst.push_back(s.Apply(p));
  for (const auto& p : RandomPoints(40, 6, 200)) dst.push_back(p);  // Clutter.
  IcpOptions o;
  o.max_pair_distance = 10;
  auto r = RobustIcp2d(src, dst, Similarity2d(), o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  double err = 0;
  for (const auto& p : src) err = std::max(err, (r->transform.Apply(p) - s.Apply(p)).norm());
  EXPECT_LT(err, 0.05);
}

TEST(OrbitalCheck, DefaultOptionsPassCheck) {
  EXPECT_TRUE(OrbitalCheckOptions().Check().ok());
  OrbitalCheckOptions o;
  o.pass_threshold = 2;
  EXPECT_NE(o.Check().message().find("pass_threshold"), std::string::npos);
}

}  // namespace
}  // namespace helimap::geomatch
