// The kd-tree search's results are pinned to a reference: a plain re-implementation, in this file,
// of the best-bin-first search of docs/features.md over the nodes read back from the serialized
// index blob (std::priority_queue, full distances, a visited set). Matcher's own search is
// optimized (compact in-memory nodes, early-abandoned distances, a reused heap, prefetching); these
// tests assert that it returns exactly the same neighbours, with bit-identical distances, for
// float32 and uint8 rows, several tree counts, check budgets and k, and on data full of ties.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <functional>
#include <iterator>
#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>
#include <queue>
#include <set>
#include <tuple>
#include <utility>
#include <vector>

#include "base/checksum.h"
#include "features/matcher.h"
#include "tests/features/synthetic_descriptors.h"

namespace helimap::features {
namespace {

using test_data::NoisyCopies;
// 40 clusters: the golden tree hashes below were computed on these sets.
cv::Mat ClusteredFloat(int rows, int dim, uint64_t seed) {
  return test_data::ClusteredFloat(rows, dim, seed, 40);
}

// ---- The reference: the documented blob layout and the search as docs/features.md states it. ----

struct RefNode {
  int32_t dim, a, b;
  float cut;
};

uint32_t U32At(const std::vector<uint8_t>& blob, size_t off) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= static_cast<uint32_t>(blob[off + i]) << (8 * i);
  return v;
}

// The trees of a kd-tree blob (header 80 bytes; payload: u32 0, u32 T, per tree u32 N + N nodes).
std::vector<std::vector<RefNode>> ReadTrees(const std::vector<uint8_t>& blob) {
  size_t off = 80;
  EXPECT_EQ(U32At(blob, off), 0u);
  off += 4;
  const uint32_t trees = U32At(blob, off);
  off += 4;
  std::vector<std::vector<RefNode>> out(trees);
  for (auto& tree : out) {
    const uint32_t n = U32At(blob, off);
    off += 4;
    tree.resize(n);
    for (RefNode& node : tree) {
      node.dim = static_cast<int32_t>(U32At(blob, off));
      const uint32_t cut_bits = U32At(blob, off + 4);
      std::memcpy(&node.cut, &cut_bits, 4);
      node.a = static_cast<int32_t>(U32At(blob, off + 8));
      node.b = static_cast<int32_t>(U32At(blob, off + 12));
      off += 16;
    }
  }
  return out;
}

// Squared L2 exactly as the matcher defines it (docs/features.md): float32 in eight lanes
// (lane k sums the dimensions i with i mod 8 = k of the first floor(cols/8)*8), combined as
// ((l0+l1)+(l2+l3))+((l4+l5)+(l6+l7)), then the remaining dimensions added in order; uint8
// exactly in integers.
float RefDistance(const cv::Mat& m, int row, const cv::Mat& q, int qrow) {
  const int cols = m.cols;
  if (m.type() == CV_8U) {
    int64_t s = 0;
    for (int i = 0; i < cols; ++i) {
      const int d = static_cast<int>(m.at<uint8_t>(row, i)) - q.at<uint8_t>(qrow, i);
      s += d * d;
    }
    return static_cast<float>(s);
  }
  const float* x = m.ptr<float>(row);
  const float* y = q.ptr<float>(qrow);
  float lane[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  int i = 0;
  for (; i + 8 <= cols; i += 8) {
    for (int k = 0; k < 8; ++k) {
      const float d = x[i + k] - y[i + k];
      lane[k] += d * d;
    }
  }
  float sum =
      ((lane[0] + lane[1]) + (lane[2] + lane[3])) + ((lane[4] + lane[5]) + (lane[6] + lane[7]));
  for (; i < cols; ++i) {
    const float d = x[i] - y[i];
    sum += d * d;
  }
  return sum;
}

float Element(const cv::Mat& q, int qrow, int dim) {
  return q.type() == CV_8U ? static_cast<float>(q.at<uint8_t>(qrow, dim)) : q.at<float>(qrow, dim);
}

// Best-bin-first over the forest: descend every tree, then the pending branch of smallest
// (distance, tree, node) until `checks` rows were compared and k neighbours found.
std::vector<Neighbor> RefSearch(const std::vector<std::vector<RefNode>>& trees,
                                const cv::Mat& train, const cv::Mat& q, int qrow, int checks,
                                int k) {
  using Branch = std::tuple<float, int, int>;
  std::priority_queue<Branch, std::vector<Branch>, std::greater<Branch>> queue;
  std::set<std::pair<float, int>> best;  // (distance, row), at most k.
  std::vector<char> seen(static_cast<size_t>(train.rows), 0);
  int checked = 0;
  const auto full = [&] { return static_cast<int>(best.size()) >= k; };
  const auto worst = [&] { return full() ? best.rbegin()->first : INFINITY; };
  std::function<void(int, int, float)> level = [&](int t, int id, float min_distance) {
    if (min_distance > worst()) return;
    for (;;) {
      const RefNode& n = trees[static_cast<size_t>(t)][static_cast<size_t>(id)];
      if (n.dim == -1) {
        if (checked >= checks && full()) return;
        if (seen[static_cast<size_t>(n.a)]) return;
        seen[static_cast<size_t>(n.a)] = 1;
        ++checked;
        best.insert({RefDistance(train, n.a, q, qrow), n.a});
        if (static_cast<int>(best.size()) > k) best.erase(std::prev(best.end()));
        return;
      }
      const float diff = Element(q, qrow, n.dim) - n.cut;
      const int near = diff < 0 ? n.a : n.b;
      const int far = diff < 0 ? n.b : n.a;
      const float far_distance = min_distance + diff * diff;
      if (far_distance < worst()) queue.push({far_distance, t, far});
      id = near;
    }
  };
  if (train.rows == 0) return {};
  for (int t = 0; t < static_cast<int>(trees.size()); ++t) level(t, 0, 0.0f);
  while (!queue.empty() && (checked < checks || !full())) {
    const auto [d, t, id] = queue.top();
    queue.pop();
    level(t, id, d);
  }
  std::vector<Neighbor> out;
  for (const auto& [d, row] : best) out.push_back(Neighbor{row, std::sqrt(d)});
  return out;
}

// Asserts that the matcher's k-NN equal the reference's, rows and distance bits.
void ExpectSameAsReference(const Matcher& m, const cv::Mat& train, const cv::Mat& queries, int k) {
  auto blob = m.SerializeIndex();
  ASSERT_TRUE(blob.ok());
  const auto trees = ReadTrees(*blob);
  auto got = m.KnnSearch(queries, k);
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  int differing = 0;
  for (int q = 0; q < queries.rows; ++q) {
    const std::vector<Neighbor> want = RefSearch(trees, train, queries, q, m.options().checks, k);
    const std::vector<Neighbor>& have = (*got)[static_cast<size_t>(q)];
    bool same = want.size() == have.size();
    for (size_t i = 0; same && i < want.size(); ++i) {
      same = want[i].train_index == have[i].train_index &&
             std::memcmp(&want[i].distance, &have[i].distance, sizeof(float)) == 0;
    }
    if (!same && ++differing <= 3) {
      ADD_FAILURE() << "query " << q << ": " << have.size() << " neighbours, first "
                    << (have.empty() ? -1 : have[0].train_index) << "; reference " << want.size()
                    << ", first " << (want.empty() ? -1 : want[0].train_index);
    }
  }
  EXPECT_EQ(differing, 0) << "of " << queries.rows << " queries";
}

struct Case {
  int trees, checks, k;
};

TEST(MatcherKdTree, SameNeighboursAsTheReferenceSearchOnFloatRows) {
  const cv::Mat train = ClusteredFloat(3000, 64, 21);
  // Near copies (the localizer's case: a close first neighbour) and far queries (long searches
  // that exhaust the checks).
  cv::Mat queries;
  cv::vconcat(NoisyCopies(train, 150, 0.03, 22), ClusteredFloat(150, 64, 23), queries);
  for (const Case c : {Case{1, 1, 1}, Case{1, 16, 2}, Case{4, 64, 2}, Case{4, 8, 3},
                       Case{8, 200, 2}, Case{4, 1000, 5}}) {
    SCOPED_TRACE(testing::Message()
                 << "trees " << c.trees << " checks " << c.checks << " k " << c.k);
    MatcherOptions o;
    o.num_trees = c.trees;
    o.checks = c.checks;
    o.seed = 5;
    auto m = Matcher::Build(train, DescriptorType::kFloat32, o);
    ASSERT_TRUE(m.ok());
    ExpectSameAsReference(*m, train, queries, c.k);
  }
}

TEST(MatcherKdTree, SameNeighboursAsTheReferenceSearchOnUint8RowsWithTies) {
  // Coarse uint8 values and duplicated rows: equal distances and equal branch priorities are
  // common, so the order of equal candidates (ties by row, branches by tree then node) matters.
  cv::Mat f = ClusteredFloat(1200, 40, 31);
  cv::Mat train;
  f.convertTo(train, CV_8U, 8.0);
  cv::Mat dup;
  cv::vconcat(train, train.rowRange(0, 400), dup);
  train = dup;
  cv::Mat queries;
  cv::vconcat(train.rowRange(0, 100), NoisyCopies(train, 200, 2.0, 32), queries);
  for (const Case c : {Case{1, 4, 2}, Case{4, 32, 2}, Case{3, 128, 4}}) {
    SCOPED_TRACE(testing::Message()
                 << "trees " << c.trees << " checks " << c.checks << " k " << c.k);
    MatcherOptions o;
    o.num_trees = c.trees;
    o.checks = c.checks;
    auto m = Matcher::Build(train, DescriptorType::kUint8, o);
    ASSERT_TRUE(m.ok());
    ExpectSameAsReference(*m, train, queries, c.k);
  }
}

TEST(MatcherKdTree, SameNeighboursWithColumnsNotAMultipleOfEightAndTinySets) {
  for (const int rows : {1, 2, 3, 17}) {
    for (const int cols : {1, 5, 20}) {
      SCOPED_TRACE(testing::Message() << rows << "x" << cols);
      const cv::Mat train = ClusteredFloat(rows, cols, 41 + rows);
      const cv::Mat queries = ClusteredFloat(30, cols, 42);
      MatcherOptions o;
      o.num_trees = 2;
      o.checks = 4;
      auto m = Matcher::Build(train, DescriptorType::kFloat32, o);
      ASSERT_TRUE(m.ok());
      ExpectSameAsReference(*m, train, queries, 3);
    }
  }
}

TEST(MatcherKdTree, LoadedIndexSearchesLikeTheReferenceAndFoundDistancesAreExact) {
  const cv::Mat train = ClusteredFloat(2500, 64, 51);
  const cv::Mat queries = NoisyCopies(train, 300, 0.05, 52);
  MatcherOptions o;
  o.checks = 32;
  auto built = Matcher::Build(train, DescriptorType::kFloat32, o);
  ASSERT_TRUE(built.ok());
  auto blob = built->SerializeIndex();
  ASSERT_TRUE(blob.ok());
  auto loaded = Matcher::Load(*blob, train, DescriptorType::kFloat32, o);
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ(*loaded->SerializeIndex(), *blob);
  ExpectSameAsReference(*loaded, train, queries, 2);
  // Every reported distance is the exact distance of its row (as brute force computes it).
  auto bf = Matcher::Build(train, DescriptorType::kFloat32, [] {
    MatcherOptions b;
    b.algorithm = MatchAlgorithm::kBruteForce;
    return b;
  }());
  ASSERT_TRUE(bf.ok());
  auto got = loaded->KnnSearch(queries, 2);
  auto exact = bf->KnnSearch(queries, 1);
  ASSERT_TRUE(got.ok() && exact.ok());
  int exact_first = 0;
  for (int q = 0; q < queries.rows; ++q) {
    for (const Neighbor& n : (*got)[static_cast<size_t>(q)]) {
      EXPECT_EQ(n.distance, std::sqrt(RefDistance(train, n.train_index, queries, q)));
    }
    exact_first += (*got)[static_cast<size_t>(q)][0].train_index ==
                   (*exact)[static_cast<size_t>(q)][0].train_index;
  }
  EXPECT_GE(exact_first, queries.rows * 95 / 100);
}

// Deterministic rows without floating-point randomness: an integer LCG, values / 64 (exact floats),
// 16 clusters.
cv::Mat LcgRows(int rows, int cols, uint32_t seed, bool u8) {
  cv::Mat m(rows, cols, u8 ? CV_8U : CV_32F);
  uint32_t x = seed;
  const auto next = [&] {
    x = x * 1664525u + 1013904223u;
    return x >> 8;
  };
  for (int r = 0; r < rows; ++r) {
    const uint32_t c = next() % 16;
    for (int d = 0; d < cols; ++d) {
      const int v = static_cast<int>((c * 37 + static_cast<uint32_t>(d) * 11) % 128) +
                    static_cast<int>(next() % 64);
      if (u8) {
        m.at<uint8_t>(r, d) = static_cast<uint8_t>(v);
      } else {
        m.at<float>(r, d) = static_cast<float>(v) / 64.0f;
      }
    }
  }
  return m;
}

TEST(MatcherKdTree, BuildGivesTheTreesOfTheOriginalImplementation) {
  // XXH3-64 of the serialized index as built by the implementation before the build was sped up
  // (column-major split reads, typed mean/variance, top-5 selection without a sort; matcher.cc
  // at e3c2d09): the trees, and so every stored blob and search result, are unchanged.
  struct Golden {
    bool u8;
    int cols;
    uint64_t hash;
  };
  for (const Golden g :
       {Golden{false, 64, 0xa30f3cf2a1f04874ull}, Golden{true, 48, 0x814ad2dc053fbd87ull}}) {
    SCOPED_TRACE(g.u8 ? "uint8" : "float32");
    MatcherOptions o;
    o.num_trees = 3;
    o.seed = 11;
    auto m = Matcher::Build(LcgRows(3000, g.cols, 7, g.u8),
                            g.u8 ? DescriptorType::kUint8 : DescriptorType::kFloat32, o);
    ASSERT_TRUE(m.ok());
    auto blob = m->SerializeIndex();
    ASSERT_TRUE(blob.ok());
    EXPECT_EQ(blob->size(), 288056u);
    EXPECT_EQ(Xxh3_64(blob->data(), blob->size()), g.hash);
  }
}

TEST(MatcherKdTree, BlobsWhoseNodesAreNotInPreorderAreRejected) {
  const cv::Mat train = ClusteredFloat(50, 16, 61);
  MatcherOptions o;
  o.num_trees = 1;
  auto m = Matcher::Build(train, DescriptorType::kFloat32, o);
  ASSERT_TRUE(m.ok());
  auto blob = m->SerializeIndex();
  ASSERT_TRUE(blob.ok());
  // Move the root's child b one node later (still after a, inside the tree) and reseal: the
  // per-node checks pass, but the layout is no longer a preorder.
  std::vector<uint8_t> bad = *blob;
  const size_t root = 80 + 4 + 4 + 4;  // Payload: reserved, tree count, node count.
  uint32_t b = U32At(bad, root + 12);
  ++b;
  for (int i = 0; i < 4; ++i) bad[root + 12 + i] = static_cast<uint8_t>(b >> (8 * i));
  // Reseal: payload checksum (offset 64) and header checksum (offset 72).
  const auto put64 = [&](size_t off, uint64_t v) {
    for (int i = 0; i < 8; ++i) bad[off + i] = static_cast<uint8_t>(v >> (8 * i));
  };
  put64(64, Xxh3_64(bad.data() + 80, bad.size() - 80));
  put64(72, Xxh3_64(bad.data(), 72));
  auto loaded = Matcher::Load(bad, train, DescriptorType::kFloat32, o);
  ASSERT_FALSE(loaded.ok());
  EXPECT_EQ(loaded.status().code(), StatusCode::kCorruption);
  EXPECT_NE(loaded.status().message().find("preorder"), std::string::npos)
      << loaded.status().ToString();
}

}  // namespace
}  // namespace helimap::features
