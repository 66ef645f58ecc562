// ADC search over PQ codes: exact against brute force on the reconstructions, recall on noisy
// copies, deterministic across thread counts, filters like Matcher::Match, bounds-checked input.
#include "features/pq_search.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <opencv2/core/utility.hpp>
#include <vector>

namespace helimap::features {
namespace {

// Clustered 64-d float rows resembling SURF descriptors.
cv::Mat Clustered(int rows, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat centres(60, 64, CV_32F);
  rng.fill(centres, cv::RNG::UNIFORM, -0.3, 0.3);
  cv::Mat out(rows, 64, CV_32F);
  for (int r = 0; r < rows; ++r) {
    const int c = rng.uniform(0, 60);
    for (int d = 0; d < 64; ++d) {
      out.at<float>(r, d) = centres.at<float>(c, d) + static_cast<float>(rng.gaussian(0.08));
    }
  }
  return out;
}

cv::Mat Noisy(const cv::Mat& rows, double sigma, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat noise(rows.size(), CV_32F);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, sigma);
  return rows + noise;
}

struct Fixture {
  DescriptorCodec codec;
  cv::Mat train, codes;
};

Fixture Make(const char* encoding, int rows) {
  Fixture f;
  f.train = Clustered(rows, 11);
  f.codec = *DescriptorCodec::Train(f.train, *ParseCompression(encoding));
  f.codes = *f.codec.Encode(f.train);
  return f;
}

TEST(PqSearch, AdcDistancesAreExactDistancesToTheReconstructions) {
  for (const char* encoding : {"pq16", "pca32_pq8"}) {
    const Fixture f = Make(encoding, 1500);
    auto searcher = PqSearcher::Create(f.codec, f.codes.data, f.codes.total());
    ASSERT_TRUE(searcher.ok()) << searcher.status().ToString();
    EXPECT_EQ(searcher->size(), 1500);
    const cv::Mat queries = Noisy(f.train.rowRange(0, 60), 0.05, 3);
    auto knn = searcher->KnnSearch(queries, 5);
    ASSERT_TRUE(knn.ok());
    const cv::Mat recon = *f.codec.Decode(f.codes);
    const cv::Mat projected = *f.codec.Project(queries);
    for (int q = 0; q < queries.rows; ++q) {
      std::vector<std::pair<double, int>> all;
      for (int i = 0; i < recon.rows; ++i) {
        all.emplace_back(cv::norm(projected.row(q), recon.row(i), cv::NORM_L2), i);
      }
      std::sort(all.begin(), all.end());
      const auto& n = (*knn)[q];
      ASSERT_EQ(n.size(), 5u);
      for (size_t j = 0; j < n.size(); ++j) {
        EXPECT_NEAR(n[j].distance, all[j].first, 1e-4) << encoding << " q " << q << " j " << j;
        if (j > 0) {
          EXPECT_LE(n[j - 1].distance, n[j].distance);
        }
      }
      EXPECT_EQ(n[0].train_index, all[0].second);
    }
  }
}

TEST(PqSearch, FullSpaceEstimateAddsTheDroppedTermsAndTracksTrueDistances) {
  const Fixture f = Make("pca32_pq8", 1500);
  EXPECT_GT(f.codec.pq_mean_residual_sq(), 0.0f);
  EXPECT_GT(f.codec.pq_mean_distortion_sq(), 0.0f);
  auto recon = PqSearcher::Create(f.codec, f.codes.data, f.codes.total());
  PqSearchOptions full_options;
  full_options.distance = PqDistance::kFullSpaceEstimate;
  auto full = PqSearcher::Create(f.codec, f.codes.data, f.codes.total(), full_options);
  ASSERT_TRUE(recon.ok() && full.ok());
  const cv::Mat queries = Clustered(200, 21);  // Unrelated rows: their distances are "typical".
  auto a = recon->KnnSearch(queries, 20);
  auto b = full->KnnSearch(queries, 20);
  ASSERT_TRUE(a.ok() && b.ok());
  std::vector<float> residual;
  ASSERT_TRUE(f.codec.Project(queries, &residual).ok());
  double ratio_sum = 0;
  int n = 0;
  for (int q = 0; q < queries.rows; ++q) {
    for (size_t j = 0; j < (*a)[q].size(); ++j) {
      // Same neighbours, same order; squared distances differ by the per-query constant.
      ASSERT_EQ((*a)[q][j].train_index, (*b)[q][j].train_index);
      const double da = (*a)[q][j].distance;
      const double db = (*b)[q][j].distance;
      EXPECT_NEAR(db * db - da * da,
                  residual[q] + f.codec.pq_mean_residual_sq() + f.codec.pq_mean_distortion_sq(),
                  1e-3 * db * db);
      const double truth = cv::norm(queries.row(q), f.train.row((*b)[q][j].train_index));
      ratio_sum += db * db / (truth * truth);
      ++n;
    }
  }
  // On average the estimate is close to the true squared distance (the reconstruction distance is
  // biased low: it drops the PCA residual and the quantization error).
  EXPECT_NEAR(ratio_sum / n, 1.0, 0.15);
  double recon_ratio = 0;
  for (int q = 0; q < queries.rows; ++q) {
    const double da = (*a)[q][0].distance;
    const double truth = cv::norm(queries.row(q), f.train.row((*a)[q][0].train_index));
    recon_ratio += da * da / (truth * truth);
  }
  EXPECT_LT(recon_ratio / queries.rows, 0.9);
}

TEST(PqSearch, FindsTheSourceRowOfNoisyCopies) {
  const Fixture f = Make("pq16", 2000);
  auto searcher = PqSearcher::Create(f.codec, f.codes.data, f.codes.total());
  ASSERT_TRUE(searcher.ok());
  const cv::Mat queries = Noisy(f.train.rowRange(0, 400), 0.02, 5);
  auto knn = searcher->KnnSearch(queries, 10);
  ASSERT_TRUE(knn.ok());
  int at1 = 0, at10 = 0;
  for (int q = 0; q < queries.rows; ++q) {
    const auto& n = (*knn)[q];
    at1 += n[0].train_index == q;
    at10 += std::any_of(n.begin(), n.end(), [&](const Neighbor& x) { return x.train_index == q; });
  }
  // 16 bytes instead of 256: most sources rank first, nearly all within ten.
  EXPECT_GT(at1, 0.6 * queries.rows);
  EXPECT_GT(at10, 0.95 * queries.rows);
}

TEST(PqSearch, DeterministicAcrossThreadCountsAndTiesGoToTheLowerRow) {
  Fixture f = Make("pq8", 800);
  // Rows 10 and 500 get identical codes: equal distances, row 10 first.
  f.codes.row(10).copyTo(f.codes.row(500));
  auto searcher = PqSearcher::Create(f.codec, f.codes.data, f.codes.total());
  ASSERT_TRUE(searcher.ok());
  const cv::Mat queries = Noisy(f.train, 0.03, 9);
  const int threads = cv::getNumThreads();
  cv::setNumThreads(1);
  auto one = searcher->KnnSearch(queries, 3);
  cv::setNumThreads(threads);
  auto many = searcher->KnnSearch(queries, 3);
  ASSERT_TRUE(one.ok() && many.ok());
  for (size_t q = 0; q < one->size(); ++q) {
    ASSERT_EQ((*one)[q].size(), (*many)[q].size());
    for (size_t j = 0; j < (*one)[q].size(); ++j) {
      EXPECT_EQ((*one)[q][j].train_index, (*many)[q][j].train_index);
      EXPECT_EQ((*one)[q][j].distance, (*many)[q][j].distance);
    }
  }
  auto tie = searcher->KnnSearch(f.train.row(10), 2);
  ASSERT_TRUE(tie.ok());
  EXPECT_EQ((*tie)[0][0].train_index, 10);
  EXPECT_EQ((*tie)[0][1].train_index, 500);
  EXPECT_EQ((*tie)[0][0].distance, (*tie)[0][1].distance);
}

TEST(PqSearch, MatchAppliesTheRatioTestAndCrossCheck) {
  Fixture f = Make("pq16", 600);
  f.codes.row(0).copyTo(f.codes.row(1));  // Row 0 has an identical twin: ambiguous.
  auto searcher = PqSearcher::Create(f.codec, f.codes.data, f.codes.total());
  ASSERT_TRUE(searcher.ok());
  const cv::Mat queries = Noisy(f.train.rowRange(0, 100), 0.01, 13);
  MatcherOptions o;
  MatchStats stats;
  auto matches = searcher->Match(queries, o, &stats);
  ASSERT_TRUE(matches.ok());
  EXPECT_EQ(stats.num_queries, 100);
  EXPECT_EQ(stats.num_with_neighbor, 100);
  EXPECT_EQ(static_cast<int>(matches->size()), stats.num_after_cross_check);
  for (const cv::DMatch& m : *matches) {
    EXPECT_NE(m.queryIdx, 0);  // d1 == d2 fails the ratio test.
    EXPECT_NE(m.queryIdx, 1);
  }
  EXPECT_GT(matches->size(), 50u);
  o.ratio_test = false;
  auto all = searcher->Match(queries, o);
  ASSERT_TRUE(all.ok());
  EXPECT_EQ(all->size(), 100u);
  // Cross check: two queries near the same row keep only the closer one.
  o.cross_check = true;
  cv::Mat pair;
  cv::vconcat(Noisy(f.train.row(5), 0.001, 1), Noisy(f.train.row(5), 0.02, 2), pair);
  auto mutual = searcher->Match(pair, o);
  ASSERT_TRUE(mutual.ok());
  ASSERT_EQ(mutual->size(), 1u);
  EXPECT_EQ((*mutual)[0].queryIdx, 0);
  o.ratio = 0;
  EXPECT_EQ(searcher->Match(pair, o).status().code(), StatusCode::kInvalidArgument);
}

TEST(PqSearch, RatioTestCorrectionFollowsItsFormulaAndKeepsMoreMatches) {
  const Fixture f = Make("pca32_pq8", 1500);
  auto corrected = PqSearcher::Create(f.codec, f.codes.data, f.codes.total());
  PqSearchOptions plain_options;
  plain_options.ratio_test_correction = false;
  plain_options.distance = PqDistance::kFullSpaceEstimate;
  auto plain = PqSearcher::Create(f.codec, f.codes.data, f.codes.total(), plain_options);
  ASSERT_TRUE(corrected.ok() && plain.ok());
  const double xi = f.codec.pq_mean_distortion_sq();
  ASSERT_GT(xi, 0.0);
  // A pair on each side of the corrected threshold, both failing the plain test.
  const float d2 = 1.0f;
  const double limit_sq = 0.64 * (1.0 + xi) + xi;  // d1^2 at which the corrected test flips.
  const float inside = static_cast<float>(std::sqrt(limit_sq) * 0.99);
  const float outside = static_cast<float>(std::sqrt(limit_sq) * 1.01);
  ASSERT_GT(inside, 0.8f);
  EXPECT_TRUE(corrected->PassesRatioTest(inside, d2, 0.8));
  EXPECT_FALSE(corrected->PassesRatioTest(outside, d2, 0.8));
  EXPECT_FALSE(plain->PassesRatioTest(inside, d2, 0.8));
  EXPECT_TRUE(plain->PassesRatioTest(0.79f, d2, 0.8));
  // Match(): the corrected test keeps a superset; reported distances follow the distance kind.
  const cv::Mat queries = Noisy(f.train.rowRange(0, 300), 0.05, 23);
  MatcherOptions o;
  auto a = corrected->Match(queries, o);
  auto b = plain->Match(queries, o);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_GT(a->size(), b->size());
  size_t j = 0;
  for (const cv::DMatch& m : *b) {
    while (j < a->size() && (*a)[j].queryIdx < m.queryIdx) ++j;
    ASSERT_LT(j, a->size());
    EXPECT_EQ((*a)[j].queryIdx, m.queryIdx);
    EXPECT_EQ((*a)[j].trainIdx, m.trainIdx);
  }
  auto full_knn = plain->KnnSearch(queries, 1);
  ASSERT_TRUE(full_knn.ok());
  for (const cv::DMatch& m : *b) {
    EXPECT_FLOAT_EQ(m.distance, (*full_knn)[m.queryIdx][0].distance);
  }
}

TEST(PqSearch, RejectsBadInput) {
  CodecOptions o = *ParseCompression("pq8");
  o.pq_centroids = 16;
  const cv::Mat train = Clustered(300, 17);
  const DescriptorCodec codec = *DescriptorCodec::Train(train, o);
  cv::Mat codes = *codec.Encode(train);
  EXPECT_EQ(PqSearcher::Create(codec, codes.data, codes.total() - 3).status().code(),
            StatusCode::kCorruption);
  codes.at<uint8_t>(7, 2) = 16;  // >= K
  auto bad = PqSearcher::Create(codec, codes.data, codes.total());
  EXPECT_EQ(bad.status().code(), StatusCode::kCorruption);
  EXPECT_NE(bad.status().message().find("row 7"), std::string::npos);
  codes.at<uint8_t>(7, 2) = 15;
  auto searcher = PqSearcher::Create(codec, codes.data, codes.total());
  ASSERT_TRUE(searcher.ok());
  EXPECT_FALSE(searcher->KnnSearch(cv::Mat::zeros(2, 32, CV_32F), 1).ok());
  EXPECT_FALSE(searcher->KnnSearch(cv::Mat::zeros(2, 64, CV_8U), 1).ok());
  EXPECT_FALSE(searcher->KnnSearch(train.rowRange(0, 2), 0).ok());
  // k larger than the set: all rows.
  auto knn = searcher->KnnSearch(train.rowRange(0, 2), 1000);
  ASSERT_TRUE(knn.ok());
  EXPECT_EQ((*knn)[0].size(), 300u);
  // An empty code set gives empty neighbour lists.
  auto empty = PqSearcher::Create(codec, nullptr, 0);
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE((*empty->KnnSearch(train.rowRange(0, 2), 2))[0].empty());
  // Not a PQ codec.
  const DescriptorCodec u8 = *DescriptorCodec::Train(train, *ParseCompression("u8"));
  EXPECT_EQ(PqSearcher::Create(u8, codes.data, codes.total()).status().code(),
            StatusCode::kInvalidArgument);
}

TEST(PqSearch, OneCallFormLoadsTheTileCodebook) {
  const Fixture f = Make("pca32_pq8", 700);
  const std::vector<uint8_t> book = f.codec.SerializeCodebook();
  const cv::Mat queries = f.train.rowRange(100, 110);
  auto knn =
      PqKnnSearch("pca32_pq8", book.data(), book.size(), f.codes.data, f.codes.total(), queries, 1);
  ASSERT_TRUE(knn.ok()) << knn.status().ToString();
  auto direct = PqSearcher::Create(f.codec, f.codes.data, f.codes.total())->KnnSearch(queries, 1);
  for (int q = 0; q < 10; ++q) EXPECT_EQ((*knn)[q][0].train_index, (*direct)[q][0].train_index);
  std::vector<uint8_t> damaged = book;
  damaged[40] ^= 1;
  EXPECT_EQ(PqKnnSearch("pca32_pq8", damaged.data(), damaged.size(), f.codes.data, f.codes.total(),
                        queries, 1)
                .status()
                .code(),
            StatusCode::kCorruption);
  EXPECT_FALSE(
      PqKnnSearch("pca32_pq4", book.data(), book.size(), f.codes.data, f.codes.total(), queries, 1)
          .ok());
}

}  // namespace
}  // namespace helimap::features
