// Graph comparison of two 2-D feature sets (papers/001, sections 2.2 and 4): the minimum spanning
// tree (MST) of each set's positions outlines the spatial pattern of the salient features; two
// views of the same ground share most MST edges, a drifted map shares few. The score is the
// graph-edit-distance form used by the paper: the fraction of edges the two trees share, an edge
// being shared when both of its end points correspond (lie within a tolerance) after the current
// alignment. Before the trees are built, the denser set is thinned by dropping the feature that
// crowds its neighbour most (the weaker of the closest pair) until both sets have the same count,
// as the paper prescribes so that the trees have the same number of edges.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace helimap::geomatch {

// An undirected edge between points `a` and `b` (indices into the point set), a < b.
struct GraphEdge {
  int a = 0;
  int b = 0;
  double length = 0.0;  // Euclidean length, in the points' units.
};

// The Euclidean minimum spanning tree of `points` (Prim's algorithm, O(n^2), deterministic: ties
// go to the lower index). n - 1 edges for n >= 2 points, none otherwise.
std::vector<GraphEdge> MinimumSpanningTree(const std::vector<Eigen::Vector2d>& points);

// Indices (ascending) of the `target_count` points kept after repeatedly dropping, from the
// closest remaining pair, the point with the lower `strength` (ties: the higher index). Keeps all
// when target_count >= points.size(). `strength` may be empty (all equal).
std::vector<int> ThinByCrowding(const std::vector<Eigen::Vector2d>& points,
                                const std::vector<double>& strength, int target_count);

// The fraction of edges shared by tree `ta` over points `pa` and tree `tb` over points `pb`:
// |shared| / max(|ta|, |tb|), an edge (i, j) of ta being shared when tb has an edge (k, l) with
// |pa[i] - pb[k]| <= tolerance and |pa[j] - pb[l]| <= tolerance (or crossed). 0 when either tree
// is empty. `pa` and `pb` must be in the same (aligned) frame.
double SharedEdgeFraction(const std::vector<Eigen::Vector2d>& pa, const std::vector<GraphEdge>& ta,
                          const std::vector<Eigen::Vector2d>& pb, const std::vector<GraphEdge>& tb,
                          double tolerance);

// Thins the denser of `pa`/`pb` to the other's count, builds both MSTs and returns
// SharedEdgeFraction(). The thinned trees are returned through the optional outputs (indices
// into the thinned point lists given by *kept_a / *kept_b).
double MstSimilarity(const std::vector<Eigen::Vector2d>& pa, const std::vector<double>& strength_a,
                     const std::vector<Eigen::Vector2d>& pb, const std::vector<double>& strength_b,
                     double tolerance, std::vector<int>* kept_a = nullptr,
                     std::vector<int>* kept_b = nullptr);

// A steadier form of MstSimilarity() for sets sorted strongest first: the median over `draws`
// scores, draw i using only the strongest n_i points of each set (then thinned as above), with
// n_i spread evenly over [(1 - spread) * n, n], n = min(count, |pa|, |pb|) (at least 3). One MST
// score hinges on which weak features enter the tree (a feature more or less re-routes several
// edges); the median over nested subsets of the strongest, most repeatable features steadies it
// (measured in docs/geomatch.md). draws <= 1 (or spread 0) is MstSimilarity() on the strongest
// `count` points of each set.
double MedianMstSimilarity(const std::vector<Eigen::Vector2d>& pa,
                           const std::vector<double>& strength_a,
                           const std::vector<Eigen::Vector2d>& pb,
                           const std::vector<double>& strength_b, double tolerance, int count,
                           int draws, double spread);

}  // namespace helimap::geomatch
