// One parallel-for for the whole tree: a fixed number of worker threads pulling indices from a
// shared counter. Results written to per-index slots do not depend on the thread count.
#pragma once

#include <algorithm>
#include <atomic>
#include <functional>
#include <thread>
#include <vector>

namespace helimap {

// Runs body(i) for every i in [0, n) on `threads` workers (at least one; the calling thread waits).
// body must be safe to call concurrently for different i; the order of the calls is unspecified.
inline void ParallelFor(int n, int threads, const std::function<void(int)>& body) {
  if (n <= 0) return;
  const int workers = std::max(1, std::min(threads, n));
  if (workers == 1) {
    for (int i = 0; i < n; ++i) body(i);
    return;
  }
  std::atomic<int> next{0};
  std::vector<std::thread> pool;
  pool.reserve(static_cast<size_t>(workers));
  for (int t = 0; t < workers; ++t) {
    pool.emplace_back([&] {
      for (int i = next++; i < n; i = next++) body(i);
    });
  }
  for (auto& th : pool) th.join();
}

}  // namespace helimap
