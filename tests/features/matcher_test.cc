#include "features/matcher.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/core/utility.hpp>
#include <vector>

#include "base/checksum.h"
#include "tests/features/synthetic_descriptors.h"

namespace helimap::features {
namespace {

using test_data::ClusteredFloat;
using test_data::NoisyCopies;

cv::Mat RandomBinary(int rows, int bytes, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat out(rows, bytes, CV_8U);
  rng.fill(out, cv::RNG::UNIFORM, 0, 256);
  return out;
}

// Copies of the first `rows` rows with `flips` random bits flipped.
cv::Mat FlipBits(const cv::Mat& train, int rows, int flips, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat out = train.rowRange(0, rows).clone();
  for (int r = 0; r < rows; ++r) {
    for (int f = 0; f < flips; ++f) {
      const int bit = rng.uniform(0, out.cols * 8);
      out.at<uint8_t>(r, bit / 8) ^= static_cast<uint8_t>(1u << (bit % 8));
    }
  }
  return out;
}

// Exact k nearest neighbours by a naive scan (reference for the reference).
std::vector<std::vector<Neighbor>> NaiveKnn(const cv::Mat& train, const cv::Mat& queries, int k,
                                            bool hamming) {
  std::vector<std::vector<Neighbor>> out;
  for (int q = 0; q < queries.rows; ++q) {
    std::vector<std::pair<double, int>> all;
    for (int t = 0; t < train.rows; ++t) {
      const double d = hamming ? cv::norm(queries.row(q), train.row(t), cv::NORM_HAMMING)
                               : cv::norm(queries.row(q), train.row(t), cv::NORM_L2);
      all.emplace_back(d, t);
    }
    std::sort(all.begin(), all.end());
    std::vector<Neighbor> n;
    for (int i = 0; i < k && i < static_cast<int>(all.size()); ++i) {
      n.push_back(Neighbor{all[static_cast<size_t>(i)].second,
                           static_cast<float>(all[static_cast<size_t>(i)].first)});
    }
    out.push_back(n);
  }
  return out;
}

double Recall1(const std::vector<std::vector<Neighbor>>& got,
               const std::vector<std::vector<Neighbor>>& truth) {
  int hits = 0;
  for (size_t q = 0; q < truth.size(); ++q) {
    if (!got[q].empty() && got[q][0].train_index == truth[q][0].train_index) ++hits;
  }
  return static_cast<double>(hits) / static_cast<double>(truth.size());
}

MatcherOptions WithAlgorithm(MatchAlgorithm algorithm) {
  MatcherOptions o;
  o.algorithm = algorithm;
  return o;
}

TEST(Matcher, DefaultOptionsPassCheck) { EXPECT_TRUE(MatcherOptions().Check().ok()); }

TEST(Matcher, CheckNamesTheBadField) {
  MatcherOptions o;
  o.ratio = 1.5;
  EXPECT_NE(o.Check().message().find("ratio"), std::string::npos);
  o = MatcherOptions();
  o.min_distance_factor = 0.5;
  EXPECT_NE(o.Check().message().find("min_distance_factor"), std::string::npos);
  o = MatcherOptions();
  o.checks = 0;
  EXPECT_NE(o.Check().message().find("checks"), std::string::npos);
  o = MatcherOptions();
  o.hierarchical_leaf_size = 4;
  EXPECT_NE(o.Check().message().find("hierarchical_leaf_size"), std::string::npos);
}

TEST(Matcher, BruteForceIsExact) {
  const cv::Mat train = ClusteredFloat(300, 16, 1);
  const cv::Mat queries = ClusteredFloat(40, 16, 2);
  auto m =
      Matcher::Build(train, DescriptorType::kFloat32, WithAlgorithm(MatchAlgorithm::kBruteForce));
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  auto knn = m->KnnSearch(queries, 3);
  ASSERT_TRUE(knn.ok());
  const auto truth = NaiveKnn(train, queries, 3, false);
  for (size_t q = 0; q < truth.size(); ++q) {
    ASSERT_EQ((*knn)[q].size(), 3u);
    for (int i = 0; i < 3; ++i) {
      EXPECT_EQ((*knn)[q][i].train_index, truth[q][i].train_index);
      EXPECT_NEAR((*knn)[q][i].distance, truth[q][i].distance, 1e-4);
    }
  }
  // Binary: Hamming distances.
  const cv::Mat btrain = RandomBinary(200, 32, 3);
  const cv::Mat bqueries = RandomBinary(20, 32, 4);
  auto b =
      Matcher::Build(btrain, DescriptorType::kBinary, WithAlgorithm(MatchAlgorithm::kBruteForce));
  ASSERT_TRUE(b.ok());
  auto bknn = b->KnnSearch(bqueries, 2);
  ASSERT_TRUE(bknn.ok());
  const auto btruth = NaiveKnn(btrain, bqueries, 2, true);
  for (size_t q = 0; q < btruth.size(); ++q) {
    EXPECT_EQ((*bknn)[q][0].distance, btruth[q][0].distance);
    EXPECT_EQ((*bknn)[q][1].distance, btruth[q][1].distance);
  }
}

TEST(Matcher, KdTreeRecallAgainstBruteForce) {
  const cv::Mat train = ClusteredFloat(4000, 64, 5);
  const cv::Mat queries = NoisyCopies(train, 500, 0.05, 6);
  MatcherOptions o = WithAlgorithm(MatchAlgorithm::kFlannKdTree);
  o.checks = 128;
  auto kd = Matcher::Build(train, DescriptorType::kFloat32, o);
  auto bf =
      Matcher::Build(train, DescriptorType::kFloat32, WithAlgorithm(MatchAlgorithm::kBruteForce));
  ASSERT_TRUE(kd.ok() && bf.ok());
  auto got = kd->KnnSearch(queries, 2);
  auto truth = bf->KnnSearch(queries, 2);
  ASSERT_TRUE(got.ok() && truth.ok());
  EXPECT_GE(Recall1(*got, *truth), 0.95);
  // Approximate distances are real distances of real rows: never below the exact ones.
  for (size_t q = 0; q < truth->size(); ++q) {
    EXPECT_GE((*got)[q][0].distance + 1e-5f, (*truth)[q][0].distance);
  }
  // More checks, at least as good.
  o.checks = 1024;
  auto kd_more = Matcher::Build(train, DescriptorType::kFloat32, o);
  ASSERT_TRUE(kd_more.ok());
  auto got_more = kd_more->KnnSearch(queries, 2);
  ASSERT_TRUE(got_more.ok());
  EXPECT_GE(Recall1(*got_more, *truth), Recall1(*got, *truth) - 1e-9);
  EXPECT_GE(Recall1(*got_more, *truth), 0.99);
}

TEST(Matcher, KdTreeOnUint8Descriptors) {
  cv::Mat f = ClusteredFloat(2000, 128, 7);
  cv::Mat train;
  f.convertTo(train, CV_8U, 100.0);
  cv::Mat fq = NoisyCopies(f, 200, 0.02, 8);
  cv::Mat queries;
  fq.convertTo(queries, CV_8U, 100.0);
  auto kd =
      Matcher::Build(train, DescriptorType::kUint8, WithAlgorithm(MatchAlgorithm::kFlannKdTree));
  ASSERT_TRUE(kd.ok()) << kd.status().ToString();
  auto got = kd->KnnSearch(queries, 1);
  ASSERT_TRUE(got.ok());
  EXPECT_GE(Recall1(*got, NaiveKnn(train, queries, 1, false)), 0.95);
}

TEST(Matcher, LshAndHierarchicalRecallOnBinary) {
  const cv::Mat train = RandomBinary(3000, 32, 9);
  const cv::Mat queries = FlipBits(train, 300, 20, 10);
  const auto truth = NaiveKnn(train, queries, 1, true);
  for (MatchAlgorithm a : {MatchAlgorithm::kFlannLsh, MatchAlgorithm::kFlannHierarchical}) {
    SCOPED_TRACE(MatchAlgorithmName(a));
    MatcherOptions o = WithAlgorithm(a);
    o.checks = 256;
    auto m = Matcher::Build(train, DescriptorType::kBinary, o);
    ASSERT_TRUE(m.ok()) << m.status().ToString();
    auto got = m->KnnSearch(queries, 1);
    ASSERT_TRUE(got.ok());
    EXPECT_GE(Recall1(*got, truth), 0.9);
  }
}

TEST(Matcher, HierarchicalWorksOnFloat) {
  const cv::Mat train = ClusteredFloat(3000, 32, 11);
  const cv::Mat queries = NoisyCopies(train, 300, 0.03, 12);
  MatcherOptions o = WithAlgorithm(MatchAlgorithm::kFlannHierarchical);
  o.checks = 256;
  auto m = Matcher::Build(train, DescriptorType::kFloat32, o);
  ASSERT_TRUE(m.ok());
  auto got = m->KnnSearch(queries, 1);
  ASSERT_TRUE(got.ok());
  EXPECT_GE(Recall1(*got, NaiveKnn(train, queries, 1, false)), 0.95);
}

TEST(Matcher, RejectsAlgorithmsThatDoNotFitTheDescriptors) {
  EXPECT_EQ(Matcher::Build(RandomBinary(10, 32, 1), DescriptorType::kBinary,
                           WithAlgorithm(MatchAlgorithm::kFlannKdTree))
                .status()
                .code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(Matcher::Build(ClusteredFloat(10, 8, 1), DescriptorType::kFloat32,
                           WithAlgorithm(MatchAlgorithm::kFlannLsh))
                .status()
                .code(),
            StatusCode::kInvalidArgument);
  // Wrong matrix type for the declared descriptor type.
  EXPECT_EQ(Matcher::Build(RandomBinary(10, 32, 1), DescriptorType::kFloat32, MatcherOptions())
                .status()
                .code(),
            StatusCode::kInvalidArgument);
  auto m = Matcher::Build(ClusteredFloat(10, 8, 1), DescriptorType::kFloat32, MatcherOptions());
  ASSERT_TRUE(m.ok());
  EXPECT_EQ(m->KnnSearch(ClusteredFloat(3, 9, 1), 1).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(m->KnnSearch(ClusteredFloat(3, 8, 1), 0).status().code(), StatusCode::kInvalidArgument);
}

TEST(Matcher, DeterministicForASeedAndAcrossThreadCounts) {
  const cv::Mat train = ClusteredFloat(2000, 32, 13);
  const cv::Mat queries = NoisyCopies(train, 300, 0.1, 14);
  MatcherOptions o = WithAlgorithm(MatchAlgorithm::kFlannKdTree);
  o.checks = 16;  // Approximate enough that tree shapes matter.
  o.seed = 42;
  auto a = Matcher::Build(train, DescriptorType::kFloat32, o);
  auto b = Matcher::Build(train, DescriptorType::kFloat32, o);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(*a->SerializeIndex(), *b->SerializeIndex());
  o.seed = 43;
  auto c = Matcher::Build(train, DescriptorType::kFloat32, o);
  ASSERT_TRUE(c.ok());
  EXPECT_NE(*a->SerializeIndex(), *c->SerializeIndex());

  auto parallel = a->KnnSearch(queries, 2);
  const int threads = cv::getNumThreads();
  cv::setNumThreads(1);
  auto serial = a->KnnSearch(queries, 2);
  cv::setNumThreads(threads);
  ASSERT_TRUE(parallel.ok() && serial.ok());
  for (size_t q = 0; q < serial->size(); ++q) {
    ASSERT_EQ((*parallel)[q].size(), (*serial)[q].size());
    for (size_t i = 0; i < (*serial)[q].size(); ++i) {
      EXPECT_EQ((*parallel)[q][i].train_index, (*serial)[q][i].train_index);
      EXPECT_EQ((*parallel)[q][i].distance, (*serial)[q][i].distance);
    }
  }
}

struct IndexCase {
  MatchAlgorithm algorithm;
  DescriptorType type;
};

cv::Mat TrainFor(DescriptorType type, int rows) {
  if (type == DescriptorType::kBinary) return RandomBinary(rows, 32, 15);
  return ClusteredFloat(rows, 32, 15);
}

cv::Mat QueriesFor(DescriptorType type, const cv::Mat& train) {
  if (type == DescriptorType::kBinary) return FlipBits(train, 200, 30, 16);
  return NoisyCopies(train, 200, 0.2, 16);
}

const IndexCase kIndexCases[] = {
    {MatchAlgorithm::kBruteForce, DescriptorType::kFloat32},
    {MatchAlgorithm::kFlannKdTree, DescriptorType::kFloat32},
    {MatchAlgorithm::kFlannLsh, DescriptorType::kBinary},
    {MatchAlgorithm::kFlannHierarchical, DescriptorType::kBinary},
    {MatchAlgorithm::kFlannHierarchical, DescriptorType::kFloat32},
};

TEST(Matcher, SerializedIndexGivesTheSameNeighboursWithoutRebuilding) {
  for (const IndexCase& c : kIndexCases) {
    SCOPED_TRACE(MatchAlgorithmName(c.algorithm));
    const cv::Mat train = TrainFor(c.type, 1500);
    const cv::Mat queries = QueriesFor(c.type, train);
    MatcherOptions o = WithAlgorithm(c.algorithm);
    o.checks = 8;
    o.seed = 7;
    o.num_trees = 3;
    o.lsh_tables = 6;
    o.lsh_key_bits = 14;
    o.hierarchical_branching = 8;
    o.hierarchical_leaf_size = 20;
    auto built = Matcher::Build(train, c.type, o);
    ASSERT_TRUE(built.ok()) << built.status().ToString();
    auto blob = built->SerializeIndex();
    ASSERT_TRUE(blob.ok());
    // Loading with default build parameters: the blob's own are used.
    MatcherOptions search = WithAlgorithm(c.algorithm);
    search.checks = 8;
    auto loaded = Matcher::Load(*blob, train.clone(), c.type, search);
    ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
    EXPECT_EQ(loaded->options().seed, 7u);
    EXPECT_EQ(loaded->options().num_trees, 3);
    EXPECT_EQ(*loaded->SerializeIndex(), *blob);
    auto a = built->KnnSearch(queries, 2);
    auto b = loaded->KnnSearch(queries, 2);
    ASSERT_TRUE(a.ok() && b.ok());
    for (size_t q = 0; q < a->size(); ++q) {
      ASSERT_EQ((*a)[q].size(), (*b)[q].size());
      for (size_t i = 0; i < (*a)[q].size(); ++i) {
        EXPECT_EQ((*a)[q][i].train_index, (*b)[q][i].train_index);
        EXPECT_EQ((*a)[q][i].distance, (*b)[q][i].distance);
      }
    }
  }
}

TEST(Matcher, CorruptOrTruncatedBlobsAreErrorsNotCrashes) {
  for (const IndexCase& c : kIndexCases) {
    SCOPED_TRACE(MatchAlgorithmName(c.algorithm));
    const cv::Mat train = TrainFor(c.type, 300);
    MatcherOptions o = WithAlgorithm(c.algorithm);
    o.hierarchical_branching = 8;
    o.hierarchical_leaf_size = 20;
    auto built = Matcher::Build(train, c.type, o);
    ASSERT_TRUE(built.ok());
    const std::vector<uint8_t> blob = *built->SerializeIndex();
    // Every truncation.
    for (size_t n = 0; n < blob.size(); n += std::max<size_t>(1, blob.size() / 97)) {
      std::vector<uint8_t> cut(blob.begin(), blob.begin() + static_cast<long>(n));
      auto r = Matcher::Load(cut, train, c.type, o);
      ASSERT_FALSE(r.ok()) << n;
      EXPECT_EQ(r.status().code(), StatusCode::kCorruption) << r.status().ToString();
    }
    // Single-bit flips all over the blob.
    for (size_t i = 0; i < blob.size(); i += std::max<size_t>(1, blob.size() / 211)) {
      std::vector<uint8_t> bad = blob;
      bad[i] ^= 0x10;
      auto r = Matcher::Load(bad, train, c.type, o);
      EXPECT_FALSE(r.ok()) << "byte " << i;
    }
    // Padding.
    std::vector<uint8_t> padded = blob;
    padded.push_back(0);
    EXPECT_EQ(Matcher::Load(padded, train, c.type, o).status().code(), StatusCode::kCorruption);
    // Other descriptors than the index was built for.
    cv::Mat other = train.clone();
    other.ptr<uint8_t>(5)[3] ^= 1;
    EXPECT_EQ(Matcher::Load(blob, other, c.type, o).status().code(),
              StatusCode::kFailedPrecondition);
    EXPECT_EQ(Matcher::Load(blob, train.rowRange(0, 299), c.type, o).status().code(),
              StatusCode::kFailedPrecondition);
  }
  // Another algorithm than requested.
  const cv::Mat train = TrainFor(DescriptorType::kFloat32, 100);
  auto kd = Matcher::Build(train, DescriptorType::kFloat32, MatcherOptions());
  ASSERT_TRUE(kd.ok());
  EXPECT_EQ(Matcher::Load(*kd->SerializeIndex(), train, DescriptorType::kFloat32,
                          WithAlgorithm(MatchAlgorithm::kBruteForce))
                .status()
                .code(),
            StatusCode::kInvalidArgument);
}

// Rewrites the payload and header checksums of a blob (layout in docs/features.md) so that a
// mutated payload reaches the structural validation instead of the checksum test.
void Reseal(std::vector<uint8_t>* blob) {
  const uint64_t payload = Xxh3_64(blob->data() + 80, blob->size() - 80);
  for (int i = 0; i < 8; ++i) (*blob)[64 + i] = static_cast<uint8_t>(payload >> (8 * i));
  const uint64_t header = Xxh3_64(blob->data(), 72);
  for (int i = 0; i < 8; ++i) (*blob)[72 + i] = static_cast<uint8_t>(header >> (8 * i));
}

TEST(Matcher, ResealedGarbageIsRejectedOrSearchesSafely) {
  for (const IndexCase& c : kIndexCases) {
    SCOPED_TRACE(MatchAlgorithmName(c.algorithm));
    const cv::Mat train = TrainFor(c.type, 200);
    const cv::Mat queries = QueriesFor(c.type, train).rowRange(0, 20);
    MatcherOptions o = WithAlgorithm(c.algorithm);
    o.hierarchical_branching = 4;
    o.hierarchical_leaf_size = 8;
    o.lsh_tables = 2;
    o.num_trees = 2;
    auto built = Matcher::Build(train, c.type, o);
    ASSERT_TRUE(built.ok());
    const std::vector<uint8_t> blob = *built->SerializeIndex();
    cv::RNG rng(1234);
    int rejected = 0;
    for (int trial = 0; trial < 400; ++trial) {
      std::vector<uint8_t> bad = blob;
      if (bad.size() <= 80) break;
      // Overwrite 1-4 payload bytes with random values (structure fields, counts, indices).
      const int edits = rng.uniform(1, 5);
      for (int e = 0; e < edits; ++e) {
        const size_t at =
            80 + static_cast<size_t>(rng.uniform(0, static_cast<int>(bad.size() - 80)));
        bad[at] = static_cast<uint8_t>(rng.uniform(0, 256));
      }
      Reseal(&bad);
      auto loaded = Matcher::Load(bad, train, c.type, o);
      if (!loaded.ok()) {
        EXPECT_EQ(loaded.status().code(), StatusCode::kCorruption) << loaded.status().ToString();
        ++rejected;
        continue;
      }
      // Accepted (e.g. a changed split value): searching must stay in bounds.
      auto knn = loaded->KnnSearch(queries, 2);
      ASSERT_TRUE(knn.ok());
      for (const auto& n : *knn) {
        for (const Neighbor& nb : n) {
          EXPECT_GE(nb.train_index, 0);
          EXPECT_LT(nb.train_index, train.rows);
        }
      }
    }
    if (c.algorithm != MatchAlgorithm::kBruteForce) {
      EXPECT_GT(rejected, 0);
    }
  }
}

// A train set of 1-D-like points e_i * value in 4 dimensions, so that distances are obvious.
cv::Mat Points(const std::vector<std::vector<float>>& rows) {
  cv::Mat m(static_cast<int>(rows.size()), 4, CV_32F, cv::Scalar(0));
  for (size_t r = 0; r < rows.size(); ++r) {
    for (size_t c = 0; c < rows[r].size(); ++c)
      m.at<float>(static_cast<int>(r), static_cast<int>(c)) = rows[r][c];
  }
  return m;
}

TEST(Matcher, RatioTestKeepsOnlyDistinctiveMatches) {
  // Train: 0 at x=0, 1 at x=10, 2 at x=10.5, 3 at x=30.
  const cv::Mat train = Points({{0}, {10}, {10.5f}, {30}});
  // Query A at x=1: d1 = 1 (row 0), d2 = 9 (row 1): ratio 0.11, kept.
  // Query B at x=10.2: d1 = 0.2 (row 1), d2 = 0.3 (row 2): ratio 0.67 < 0.8, kept.
  // Query C at x=10.25: d1 = 0.25, d2 = 0.25: ratio 1, rejected.
  // Query D at x=20: d1 = 9.5 (row 2), d2 = 10 (row 1 / 3): ratio 0.95, rejected.
  const cv::Mat queries = Points({{1}, {10.2f}, {10.25f}, {20}});
  MatcherOptions o = WithAlgorithm(MatchAlgorithm::kBruteForce);
  auto m = Matcher::Build(train, DescriptorType::kFloat32, o);
  ASSERT_TRUE(m.ok());
  MatchStats stats;
  auto matches = m->Match(queries, &stats);
  ASSERT_TRUE(matches.ok());
  ASSERT_EQ(matches->size(), 2u);
  EXPECT_EQ((*matches)[0].queryIdx, 0);
  EXPECT_EQ((*matches)[0].trainIdx, 0);
  EXPECT_NEAR((*matches)[0].distance, 1.0f, 1e-5);
  EXPECT_EQ((*matches)[1].queryIdx, 1);
  EXPECT_EQ((*matches)[1].trainIdx, 1);
  EXPECT_EQ(stats.num_queries, 4);
  EXPECT_EQ(stats.num_with_neighbor, 4);
  EXPECT_EQ(stats.num_after_ratio, 2);
  // Off: every query matches its nearest neighbour.
  o.ratio_test = false;
  auto all = Matcher::Build(train, DescriptorType::kFloat32, o)->Match(queries);
  ASSERT_TRUE(all.ok());
  EXPECT_EQ(all->size(), 4u);
  // A stricter ratio drops B too.
  o.ratio_test = true;
  o.ratio = 0.5;
  auto strict = Matcher::Build(train, DescriptorType::kFloat32, o)->Match(queries);
  ASSERT_TRUE(strict.ok());
  EXPECT_EQ(strict->size(), 1u);
}

TEST(Matcher, MinDistanceFilterKeepsMatchesWithinKTimesTheBest) {
  const cv::Mat train = Points({{0}, {100}, {200}, {300}});
  // Nearest distances 1, 2, 3.5, 2.9 (every query far from its second neighbour).
  const cv::Mat queries = Points({{1}, {102}, {196.5f}, {302.9f}});
  MatcherOptions o = WithAlgorithm(MatchAlgorithm::kBruteForce);
  o.ratio_test = false;
  o.min_distance_factor = 3.0;
  MatchStats stats;
  auto matches = Matcher::Build(train, DescriptorType::kFloat32, o)->Match(queries, &stats);
  ASSERT_TRUE(matches.ok());
  EXPECT_NEAR(stats.min_distance, 1.0f, 1e-5);
  ASSERT_EQ(matches->size(), 3u);
  EXPECT_EQ((*matches)[0].queryIdx, 0);
  EXPECT_EQ((*matches)[1].queryIdx, 1);
  EXPECT_EQ((*matches)[2].queryIdx, 3);
  EXPECT_EQ(stats.num_after_min_distance, 3);
  // k = 2: only distances <= 2.
  o.min_distance_factor = 2.0;
  auto two = Matcher::Build(train, DescriptorType::kFloat32, o)->Match(queries);
  ASSERT_TRUE(two.ok());
  EXPECT_EQ(two->size(), 2u);
  // A floor above every distance keeps all.
  o.min_distance_floor = 4.0;
  auto floor = Matcher::Build(train, DescriptorType::kFloat32, o)->Match(queries);
  ASSERT_TRUE(floor.ok());
  EXPECT_EQ(floor->size(), 4u);
  // An exact duplicate (min distance 0) still keeps itself.
  o.min_distance_floor = 0.0;
  const cv::Mat with_exact = Points({{0}, {102}});
  auto exact = Matcher::Build(train, DescriptorType::kFloat32, o)->Match(with_exact);
  ASSERT_TRUE(exact.ok());
  ASSERT_EQ(exact->size(), 1u);
  EXPECT_EQ((*exact)[0].queryIdx, 0);
}

TEST(Matcher, CrossCheckKeepsMutualNearestNeighboursOnly) {
  const cv::Mat train = Points({{0}, {50}});
  // Both queries are nearest to train row 0; train row 0's nearest query is query 1 (x=1).
  const cv::Mat queries = Points({{3}, {1}});
  for (MatchAlgorithm a : {MatchAlgorithm::kBruteForce, MatchAlgorithm::kFlannKdTree}) {
    MatcherOptions o = WithAlgorithm(a);
    o.ratio_test = false;
    o.cross_check = true;
    MatchStats stats;
    auto matches = Matcher::Build(train, DescriptorType::kFloat32, o)->Match(queries, &stats);
    ASSERT_TRUE(matches.ok());
    ASSERT_EQ(matches->size(), 1u);
    EXPECT_EQ((*matches)[0].queryIdx, 1);
    EXPECT_EQ((*matches)[0].trainIdx, 0);
    EXPECT_EQ(stats.num_after_min_distance, 2);
    EXPECT_EQ(stats.num_after_cross_check, 1);
  }
  // Binary descriptors with LSH.
  cv::Mat btrain(2, 8, CV_8U, cv::Scalar(0));
  btrain.row(1).setTo(255);
  cv::Mat bqueries(2, 8, CV_8U, cv::Scalar(0));
  bqueries.at<uint8_t>(0, 0) = 0x07;  // 3 bits from row 0.
  bqueries.at<uint8_t>(1, 0) = 0x01;  // 1 bit from row 0.
  MatcherOptions o = WithAlgorithm(MatchAlgorithm::kBruteForce);
  o.ratio_test = false;
  o.cross_check = true;
  auto bm = Matcher::Build(btrain, DescriptorType::kBinary, o)->Match(bqueries);
  ASSERT_TRUE(bm.ok());
  ASSERT_EQ(bm->size(), 1u);
  EXPECT_EQ((*bm)[0].queryIdx, 1);
  EXPECT_EQ((*bm)[0].distance, 1.0f);
}

TEST(Matcher, EmptySetsAreHandled) {
  auto m = Matcher::Build(cv::Mat(0, 8, CV_32F), DescriptorType::kFloat32, MatcherOptions());
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  auto knn = m->KnnSearch(ClusteredFloat(3, 8, 1), 2);
  ASSERT_TRUE(knn.ok());
  for (const auto& n : *knn) EXPECT_TRUE(n.empty());
  auto matches = m->Match(ClusteredFloat(3, 8, 1));
  ASSERT_TRUE(matches.ok());
  EXPECT_TRUE(matches->empty());
  auto blob = m->SerializeIndex();
  ASSERT_TRUE(blob.ok());
  EXPECT_TRUE(
      Matcher::Load(*blob, cv::Mat(0, 8, CV_32F), DescriptorType::kFloat32, MatcherOptions()).ok());
  auto none = Matcher::Build(ClusteredFloat(5, 8, 1), DescriptorType::kFloat32, MatcherOptions())
                  ->Match(cv::Mat(0, 8, CV_32F));
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->empty());
}

}  // namespace
}  // namespace helimap::features
