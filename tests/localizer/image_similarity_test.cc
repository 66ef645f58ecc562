#include "localizer/image_similarity.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace helimap {
namespace localizer {
namespace {

// Correspondences of a query with map image `id`: `n_in` points related by `query_from_map`
// (plus pixel noise) and `n_out` random outliers.
void AddGroup(uint32_t id, const cv::Matx33d& query_from_map, int n_in, int n_out, double noise_px,
              std::mt19937_64* rng, std::vector<Correspondence>* out) {
  std::uniform_real_distribution<double> u(0.0, 600.0);
  std::normal_distribution<double> n(0.0, noise_px);
  for (int i = 0; i < n_in + n_out; ++i) {
    Correspondence c;
    c.map_image_id = id;
    c.map_px = cv::Point2f(static_cast<float>(u(*rng)), static_cast<float>(u(*rng)));
    if (i < n_in) {
      const cv::Vec3d q = query_from_map * cv::Vec3d(c.map_px.x, c.map_px.y, 1.0);
      c.query_px = cv::Point2f(static_cast<float>(q[0] / q[2] + n(*rng)),
                               static_cast<float>(q[1] / q[2] + n(*rng)));
    } else {
      c.query_px = cv::Point2f(static_cast<float>(u(*rng)), static_cast<float>(u(*rng)));
    }
    out->push_back(c);
  }
}

cv::Matx33d Similarity(double angle, double scale, double tx, double ty) {
  return {scale * std::cos(angle),
          -scale * std::sin(angle),
          tx,
          scale * std::sin(angle),
          scale * std::cos(angle),
          ty,
          0,
          0,
          1};
}

TEST(ImageSimilarity, DefaultOptionsPassCheck) {
  EXPECT_TRUE(ImageSimilarityScorer::Options().Check().ok());
  ImageSimilarityScorer::Options o;
  o.min_inliers = 2;
  EXPECT_NE(o.Check().message().find("min_inliers"), std::string::npos);
  o = ImageSimilarityScorer::Options();
  o.ransac_threshold_px = 0;
  EXPECT_NE(o.Check().message().find("ransac_threshold_px"), std::string::npos);
}

TEST(ImageSimilarity, AverageHausdorffMatchesEquation1) {
  const std::vector<cv::Point2d> g = {{0, 0}, {10, 0}};
  EXPECT_DOUBLE_EQ(AverageHausdorffDistance({{0, 1}, {10, 3}}, g), 2.0);  // (1 + 3) / 2
  EXPECT_DOUBLE_EQ(AverageHausdorffDistance({{4, 0}}, g), 4.0);           // Nearest, not paired.
  EXPECT_DOUBLE_EQ(AverageHausdorffDistance({}, g), 0.0);
  EXPECT_TRUE(std::isinf(AverageHausdorffDistance(g, {})));
}

TEST(ImageSimilarity, GroupsRejectWeakMatchesAndNormalize) {
  std::mt19937_64 rng(1);
  std::vector<Correspondence> c;
  AddGroup(7, Similarity(0.3, 1.2, 40, -20), 80, 40, 0.3, &rng, &c);  // Strong, precise.
  AddGroup(3, Similarity(-1.0, 0.8, 10, 50), 40, 20, 2.0, &rng, &c);  // Strong, noisier.
  AddGroup(9, Similarity(0.0, 1.0, 0, 0), 12, 30, 0.3, &rng, &c);     // Weak: 12 inliers < 20.
  AddGroup(5, cv::Matx33d::eye(), 0, 60, 0.0, &rng, &c);              // Outliers only.
  std::shuffle(c.begin(), c.end(), rng);
  ImageSimilarityScorer scorer((ImageSimilarityScorer::Options()));
  const SimilarityResult r = scorer.Score(c);
  ASSERT_EQ(r.images.size(), 4u);
  EXPECT_EQ(r.num_strong, 2);
  EXPECT_TRUE(r.localized());
  EXPECT_EQ(r.images[0].map_image_id, 7u);
  EXPECT_EQ(r.images[1].map_image_id, 3u);
  for (int k = 0; k < 2; ++k) {
    const ImageScore& s = r.images[k];
    EXPECT_FALSE(s.weak);
    EXPECT_NEAR(s.score, 1.0 / (1.0 + s.hausdorff_avg_px), 1e-12);
    EXPECT_EQ(static_cast<int>(s.inlier_indices.size()), s.num_inliers);
    for (int i : s.inlier_indices) EXPECT_EQ(c[i].map_image_id, s.map_image_id);
  }
  EXPECT_GE(r.images[0].num_inliers, 78);
  EXPECT_LE(r.images[0].num_inliers, 85);
  EXPECT_LT(r.images[0].hausdorff_avg_px, r.images[1].hausdorff_avg_px);
  EXPECT_NEAR(r.images[0].probability + r.images[1].probability, 1.0, 1e-12);
  EXPECT_NEAR(r.images[0].probability / r.images[1].probability,
              r.images[0].score / r.images[1].score, 1e-9);
  // The recovered transform is the one that generated the inliers.
  const cv::Matx33d t = r.images[0].query_from_map * (1.0 / r.images[0].query_from_map(2, 2));
  const cv::Matx33d truth = Similarity(0.3, 1.2, 40, -20);
  for (int i = 0; i < 2; ++i) {
    for (int j = 0; j < 2; ++j) EXPECT_NEAR(t(i, j), truth(i, j), 0.01);
  }
  for (int k = 2; k < 4; ++k) {
    EXPECT_TRUE(r.images[k].weak);
    EXPECT_EQ(r.images[k].score, 0.0);
    EXPECT_EQ(r.images[k].probability, 0.0);
  }
}

TEST(ImageSimilarity, MinInliersIsConfigurableAndAffineWorks) {
  std::mt19937_64 rng(2);
  std::vector<Correspondence> c;
  AddGroup(9, Similarity(0.5, 1.0, 5, 5), 12, 4, 0.3, &rng, &c);
  ImageSimilarityScorer::Options o;
  EXPECT_FALSE(ImageSimilarityScorer(o).Score(c).localized());
  o.min_inliers = 10;
  o.model = ImageSimilarityScorer::TransformModel::kAffine;
  const SimilarityResult r = ImageSimilarityScorer(o).Score(c);
  ASSERT_TRUE(r.localized());
  EXPECT_NEAR(r.images[0].probability, 1.0, 1e-12);
  EXPECT_GE(r.images[0].num_inliers, 12);
}

TEST(ImageSimilarity, MirroredTransformIsWeak) {
  std::mt19937_64 rng(3);
  std::vector<Correspondence> c;
  AddGroup(1, cv::Matx33d(-1, 0, 600, 0, 1, 0, 0, 0, 1), 60, 0, 0.2, &rng, &c);
  EXPECT_FALSE(ImageSimilarityScorer(ImageSimilarityScorer::Options()).Score(c).localized());
  ImageSimilarityScorer::Options o;
  o.reject_mirrored = false;
  EXPECT_TRUE(ImageSimilarityScorer(o).Score(c).localized());
}

TEST(ImageSimilarity, NothingMatchedIsNotLocalized) {
  const SimilarityResult r = ImageSimilarityScorer(ImageSimilarityScorer::Options()).Score({});
  EXPECT_FALSE(r.localized());
  EXPECT_TRUE(r.images.empty());
}

}  // namespace
}  // namespace localizer
}  // namespace helimap

namespace helimap::localizer {
namespace {

TEST(ImageSimilarity, RansacIterationsBoundedByMinInliers) {
  // 30 correspondences of which 20 would be inliers: (2/3)^4 = 0.1975 per 4-point sample, so
  // log(0.005) / log(0.8025) = 24.08 -> 25 iterations.
  EXPECT_EQ(RansacIterationsForMinInliers(30, 20, 4, 0.995, 2000), 25);
  // Affine (3-point samples) needs fewer: log(0.005) / log(1 - (2/3)^3) = 15.08 -> 16.
  EXPECT_EQ(RansacIterationsForMinInliers(30, 20, 3, 0.995, 2000), 16);
  // Exactly min_inliers points: every sample is all-inlier.
  EXPECT_EQ(RansacIterationsForMinInliers(20, 20, 4, 0.995, 2000), 1);
  // Many correspondences: the configured limit.
  EXPECT_EQ(RansacIterationsForMinInliers(1000, 20, 4, 0.995, 2000), 2000);
  EXPECT_EQ(RansacIterationsForMinInliers(0, 20, 4, 0.995, 2000), 2000);
  // Monotone in the number of correspondences.
  int last = 0;
  for (int n = 20; n <= 200; ++n) {
    const int it = RansacIterationsForMinInliers(n, 20, 4, 0.995, 1000000);
    EXPECT_GE(it, last) << n;
    last = it;
  }
}

}  // namespace
}  // namespace helimap::localizer
