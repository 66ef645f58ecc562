// Random indices that are the same on every standard library.
//
// The engines of <random> (std::mt19937, ...) are specified bit for bit by the standard, but the
// distributions are not: std::uniform_int_distribution gives different numbers from the same
// engine under libstdc++, libc++ and MSVC, so a seeded RANSAC would sample different subsets (and
// may return a different model) depending on the toolchain. UniformIndex() replaces it with
// Lemire's nearly divisionless method (D. Lemire, "Fast random integer generation in an interval",
// ACM TOMACS 29(1), 2019, Algorithm 5), written out here so that its output is fixed. It is the
// algorithm libstdc++ 12 uses for a 32-bit engine, so on GCC 12 it consumes the engine and returns
// exactly what std::uniform_int_distribution<>(0, n - 1) did.
#pragma once

#include <cstdint>
#include <random>

namespace helimap {

// Uniform integer in [0, n) from a 32-bit engine (std::mt19937, or any engine whose outputs span
// exactly [0, 2^32)); n > 0. Unbiased: rejects the few products that would favour small values.
template <typename Engine32>
uint32_t UniformIndex(Engine32* engine, uint32_t n) {
  static_assert(Engine32::min() == 0 && Engine32::max() == 0xFFFFFFFFu,
                "UniformIndex needs an engine with 32-bit outputs");
  uint64_t product = static_cast<uint64_t>(static_cast<uint32_t>((*engine)())) * n;
  uint32_t low = static_cast<uint32_t>(product);
  if (low < n) {
    const uint32_t threshold = static_cast<uint32_t>(-n) % n;  // 2^32 mod n.
    while (low < threshold) {
      product = static_cast<uint64_t>(static_cast<uint32_t>((*engine)())) * n;
      low = static_cast<uint32_t>(product);
    }
  }
  return static_cast<uint32_t>(product >> 32);
}

}  // namespace helimap
