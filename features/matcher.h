// Descriptor matching: nearest-neighbour search over a "train" descriptor set (e.g. the
// descriptors of one map tile) with selectable filters, and indices that are built once, stored in
// the map package as a byte blob and loaded on the rover without rebuilding.
//
// Search structures (all in house, deterministic for a given seed, with a documented, checksummed
// serialization; docs/features.md gives the byte layout):
//   - kBruteForce: exact linear scan, the reference.
//   - kFlannKdTree: FLANN's randomized kd-tree forest (Silpa-Anan & Hartley, CVPR 2008; Muja &
//     Lowe, VISAPP 2009), as in OpenCV's cvflann::KDTreeIndex: each tree splits at the mean of one
//     of the 5 highest-variance dimensions (estimated on 100 random points) chosen at random; a
//     query descends all trees and then explores the closest pending branches of a shared priority
//     queue until `checks` descriptors have been compared. For float32 and uint8 descriptors (L2).
//   - kFlannLsh: multi-probe locality-sensitive hashing for binary descriptors (Lv et al., VLDB
//     2007, as in cvflann::LshIndex): `lsh_tables` tables hash `lsh_key_bits` random bit positions;
//     a query probes every bucket within Hamming distance `lsh_multi_probe` of its key.
//   - kFlannHierarchical: hierarchical clustering trees (Muja & Lowe, CRV 2012, as in
//     cvflann::HierarchicalClusteringIndex): recursive clustering around `hierarchical_branching`
//     random centres, several trees, best-bin-first search limited by `checks`. Any descriptor
//     type; the recommended structure for binary descriptors.
//
// Distances: Euclidean (not squared) for float32 and uint8 descriptors, the number of differing
// bits for binary ones. Neighbours are ordered by distance, ties by train index.
//
// Filters applied by Match(), each selectable, in this order:
//   1. nearest neighbours: 2 per query when the ratio test is on, else 1;
//   2. min_distance = the smallest nearest-neighbour distance over all queries (computed before
//      any filter, as in the flight-video paper's code);
//   3. Lowe's ratio test (IJCV 2004, section 7.1): keep when d1 < ratio * d2 (a query whose search
//      found no second neighbour passes);
//   4. the flight-video paper's filter: keep when d1 <= max(min_distance_factor * min_distance,
//      min_distance_floor) (papers/000, Algorithm 1 "distance < 3 * min_dist"; "<=" so that the
//      best match survives even when min_distance is 0);
//   5. mutual (cross-check) filtering: keep query q -> train t only when q is also the nearest
//      query of t (searched with an index over the queries built with the same options).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <opencv2/core.hpp>
#include <vector>

#include "base/status.h"
#include "features/feature_extractor.h"

namespace helimap::features {

// Nearest-neighbour search structure of a Matcher.
enum class MatchAlgorithm { kBruteForce, kFlannKdTree, kFlannLsh, kFlannHierarchical };

// Returns "brute_force", "flann_kdtree", "flann_lsh" or "flann_hierarchical".
const char* MatchAlgorithmName(MatchAlgorithm algorithm);
// Parses a name written by MatchAlgorithmName(); InvalidArgument for anything else.
Expected<MatchAlgorithm> MatchAlgorithmFromName(const std::string& name);

// How a Matcher builds its index and filters matches.
struct MatcherOptions {
  MatchAlgorithm algorithm = MatchAlgorithm::kFlannKdTree;  // Search structure.
  int num_trees = 4;                // kd-trees or clustering trees in the forest; 1..64.
  int checks = 64;                  // Descriptors compared per query (kd-tree, hierarchical); >= 1.
  int lsh_tables = 12;              // LSH hash tables; 1..64.
  int lsh_key_bits = 20;            // Bits per LSH key; 1..32 and <= descriptor bits.
  int lsh_multi_probe = 2;          // LSH probes every key within this Hamming distance; 0..3.
  int hierarchical_branching = 32;  // Cluster centres per node; 2..1024.
  int hierarchical_leaf_size = 100;  // Nodes with at most this many points are leaves; >=
                                     // hierarchical_branching.
  bool ratio_test = true;            // Apply Lowe's ratio test.
  double ratio = 0.8;                // Ratio-test threshold d1 / d2; in (0, 1].
  bool cross_check = false;          // Keep only mutual nearest neighbours.
  // The paper's filter: keep d1 <= max(k * min_distance, min_distance_floor); 0 = off, else >= 1.
  double min_distance_factor = 0.0;
  // Lower bound of the paper's threshold, descriptor distance units; >= 0 (OpenCV's tutorial uses
  // 0.02 for unit-norm descriptors).
  double min_distance_floor = 0.0;
  uint64_t seed = 0;  // Seed of the randomized index construction.

  // Returns InvalidArgument naming the first field out of range.
  Status Check() const;
};

// One neighbour of a query: row of the train set and descriptor distance.
struct Neighbor {
  int train_index = -1;   // Row in the train descriptor matrix.
  float distance = 0.0f;  // Euclidean distance (float32/uint8) or Hamming distance (binary).
};

// Counts of a Match() call, per filter stage.
struct MatchStats {
  int num_queries = 0;             // Query rows.
  int num_with_neighbor = 0;       // Queries for which the search found a neighbour.
  int num_after_ratio = 0;         // ... that passed the ratio test (or all if it is off).
  int num_after_min_distance = 0;  // ... that passed the min-distance filter (or all if off).
  int num_after_cross_check = 0;   // ... that passed the cross check (or all if off): the output.
  float min_distance = 0.0f;       // Smallest nearest-neighbour distance (0 if none).
};

// The ratio-test and "distance <= max(k * min distance, floor)" filters of Match(), shared by
// every search backend (Matcher, PqSearcher). `knn[q]` holds query q's neighbours, nearest first.
// `passes_ratio(q)` decides the ratio test of query q; it is called only when options.ratio_test
// is on and the query has two neighbours. Returns one match per surviving query, in query order,
// and fills `stats` up to num_after_min_distance (num_after_cross_check = the output's size).
std::vector<cv::DMatch> FilterNeighbors(const std::vector<std::vector<Neighbor>>& knn,
                                        const MatcherOptions& options,
                                        const std::function<bool(size_t)>& passes_ratio,
                                        MatchStats* stats);

// A nearest-neighbour index over a fixed train descriptor set, with match filtering.
// Immutable after construction; copies share the index. Thread-safe: all const methods may be
// called concurrently. The train descriptor matrix is shared (cv::Mat reference counting), not
// copied; the caller must not modify its pixels afterwards (e.g. when it wraps a memory map).
class Matcher {
 public:
  // Builds the index over `train` (rows = descriptors; CV_32F for kFloat32, CV_8U otherwise).
  // Returns InvalidArgument for bad options, a matrix of the wrong type, or an algorithm that does
  // not fit the descriptor type (kd-trees need L2 descriptors, LSH binary ones).
  static Expected<Matcher> Build(const cv::Mat& train, DescriptorType type,
                                 const MatcherOptions& options);

  // Loads an index written by SerializeIndex() for the same `train` matrix, without rebuilding.
  // The blob's algorithm must equal options.algorithm; its build parameters (trees, LSH tables,
  // seed ...) replace those of `options`, whose search and filter fields are used. Returns
  // Corruption for a damaged or truncated blob (magic, version, checksums, bounds of every count
  // and offset are verified before use), FailedPrecondition when `train` is not the matrix the
  // index was built for (shape, type or content checksum differ).
  static Expected<Matcher> Load(const uint8_t* data, size_t size, const cv::Mat& train,
                                DescriptorType type, const MatcherOptions& options);
  static Expected<Matcher> Load(const std::vector<uint8_t>& blob, const cv::Mat& train,
                                DescriptorType type, const MatcherOptions& options) {
    return Load(blob.data(), blob.size(), train, type, options);
  }

  // Serializes the index (not the descriptors) into a self-describing, checksummed blob; the
  // same Matcher always gives the same bytes.
  Expected<std::vector<uint8_t>> SerializeIndex() const;

  // Up to `k` nearest neighbours of each query row, closest first (fewer when the train set is
  // smaller or, for approximate structures, the search found fewer). `queries` must have the train
  // set's type and columns. Deterministic; parallel over queries.
  Expected<std::vector<std::vector<Neighbor>>> KnnSearch(const cv::Mat& queries, int k) const;
  // The same with the search effort `checks` (>= 1) instead of options().checks (kd-tree and
  // hierarchical; the other structures ignore it).
  Expected<std::vector<std::vector<Neighbor>>> KnnSearch(const cv::Mat& queries, int k,
                                                         int checks) const;

  // Filtered matches (see the header comment), one per surviving query, ordered by query index;
  // cv::DMatch::queryIdx = query row, trainIdx = train row, distance as in Neighbor. `stats` may
  // be null.
  Expected<std::vector<cv::DMatch>> Match(const cv::Mat& queries,
                                          MatchStats* stats = nullptr) const;

  // Options in effect (for a loaded matcher, with the build parameters read from the blob).
  const MatcherOptions& options() const;
  DescriptorType descriptor_type() const;
  // Number of train descriptors.
  int size() const;

  class Impl;  // Defined in matcher.cc.

 private:
  explicit Matcher(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<const Impl> impl_;
};

}  // namespace helimap::features
