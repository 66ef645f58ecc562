// Tests of base/random.h: UniformIndex() gives fixed numbers for a seed, stays in range, and on
// libstdc++ 12 or newer draws exactly what std::uniform_int_distribution drew (so replacing the
// distribution left every seeded result, e.g. the geo-registration RANSAC, unchanged).
#include "base/random.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <vector>

namespace helimap {
namespace {

TEST(UniformIndex, FixedSequenceForASeed) {
  std::mt19937 rng(42);
  std::vector<uint32_t> got;
  for (int i = 0; i < 8; ++i) got.push_back(UniformIndex(&rng, 10));
  EXPECT_EQ(got, (std::vector<uint32_t>{3, 7, 9, 1, 7, 7, 5, 5}));
}

TEST(UniformIndex, InRangeAndRoughlyUniform) {
  std::mt19937 rng(7);
  for (uint32_t n : {1u, 2u, 3u, 1000u, 0x80000001u, 0xFFFFFFFFu}) {
    for (int i = 0; i < 1000; ++i) EXPECT_LT(UniformIndex(&rng, n), n);
  }
  std::vector<int> hist(6, 0);
  for (int i = 0; i < 60000; ++i) ++hist[UniformIndex(&rng, 6)];
  for (int h : hist) EXPECT_NEAR(h, 10000, 500);
}

#if defined(_GLIBCXX_RELEASE) && _GLIBCXX_RELEASE >= 12
TEST(UniformIndex, MatchesLibstdcxxUniformIntDistribution) {
  std::mt19937 a(123), b(123);
  for (uint32_t n : {1u, 2u, 3u, 7u, 10u, 1000u, 65537u, 0x80000001u, 0xFFFFFFFFu}) {
    std::uniform_int_distribution<size_t> d(0, n - 1);
    for (int i = 0; i < 2000; ++i) ASSERT_EQ(UniformIndex(&a, n), d(b)) << "n " << n;
  }
}
#endif

}  // namespace
}  // namespace helimap
