#include "geomatch/graph_match.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

namespace helimap::geomatch {

std::vector<GraphEdge> MinimumSpanningTree(const std::vector<Eigen::Vector2d>& points) {
  const int n = static_cast<int>(points.size());
  std::vector<GraphEdge> edges;
  if (n < 2) return edges;
  // Prim with a dense distance row: O(n^2) time, O(n) memory; exact for the Euclidean MST.
  std::vector<double> best(n, std::numeric_limits<double>::infinity());
  std::vector<int> parent(n, -1);
  std::vector<char> in_tree(n, 0);
  best[0] = 0.0;
  for (int step = 0; step < n; ++step) {
    int u = -1;
    for (int i = 0; i < n; ++i) {
      if (!in_tree[i] && (u < 0 || best[i] < best[u])) u = i;
    }
    in_tree[u] = 1;
    if (parent[u] >= 0) {
      edges.push_back({std::min(u, parent[u]), std::max(u, parent[u]), best[u]});
    }
    for (int v = 0; v < n; ++v) {
      if (in_tree[v]) continue;
      const double d = (points[u] - points[v]).norm();
      if (d < best[v]) {
        best[v] = d;
        parent[v] = u;
      }
    }
  }
  return edges;
}

std::vector<int> ThinByCrowding(const std::vector<Eigen::Vector2d>& points,
                                const std::vector<double>& strength, int target_count) {
  const int n = static_cast<int>(points.size());
  std::vector<char> alive(n, 1);
  int count = n;
  auto s = [&](int i) { return strength.empty() ? 0.0 : strength[i]; };
  // Nearest alive neighbour of each point, refreshed for the points whose neighbour was dropped.
  std::vector<int> nn(n, -1);
  std::vector<double> nd(n, std::numeric_limits<double>::infinity());
  auto refresh = [&](int i) {
    nn[i] = -1;
    nd[i] = std::numeric_limits<double>::infinity();
    for (int j = 0; j < n; ++j) {
      if (j == i || !alive[j]) continue;
      const double d = (points[i] - points[j]).squaredNorm();
      if (d < nd[i]) {
        nd[i] = d;
        nn[i] = j;
      }
    }
  };
  for (int i = 0; i < n; ++i) refresh(i);
  while (count > std::max(target_count, 0) && count > 1) {
    int i = -1;
    for (int k = 0; k < n; ++k) {
      if (alive[k] && nn[k] >= 0 && (i < 0 || nd[k] < nd[i])) i = k;
    }
    if (i < 0) break;
    const int j = nn[i];
    int drop = s(i) < s(j) ? i : s(j) < s(i) ? j : std::max(i, j);
    alive[drop] = 0;
    --count;
    for (int k = 0; k < n; ++k) {
      if (alive[k] && nn[k] == drop) refresh(k);
    }
  }
  if (target_count <= 0) return {};
  std::vector<int> kept;
  for (int i = 0; i < n; ++i) {
    if (alive[i]) kept.push_back(i);
  }
  return kept;
}

double SharedEdgeFraction(const std::vector<Eigen::Vector2d>& pa, const std::vector<GraphEdge>& ta,
                          const std::vector<Eigen::Vector2d>& pb, const std::vector<GraphEdge>& tb,
                          double tolerance) {
  if (ta.empty() || tb.empty()) return 0.0;
  const double tol2 = tolerance * tolerance;
  auto close = [&](int i, int k) { return (pa[i] - pb[k]).squaredNorm() <= tol2; };
  std::vector<char> used(tb.size(), 0);
  int shared = 0;
  for (const GraphEdge& e : ta) {
    for (size_t m = 0; m < tb.size(); ++m) {
      if (used[m]) continue;
      const GraphEdge& f = tb[m];
      if ((close(e.a, f.a) && close(e.b, f.b)) || (close(e.a, f.b) && close(e.b, f.a))) {
        used[m] = 1;
        ++shared;
        break;
      }
    }
  }
  return static_cast<double>(shared) / static_cast<double>(std::max(ta.size(), tb.size()));
}

double MstSimilarity(const std::vector<Eigen::Vector2d>& pa, const std::vector<double>& strength_a,
                     const std::vector<Eigen::Vector2d>& pb, const std::vector<double>& strength_b,
                     double tolerance, std::vector<int>* kept_a, std::vector<int>* kept_b) {
  const int n = static_cast<int>(std::min(pa.size(), pb.size()));
  const std::vector<int> ka = ThinByCrowding(pa, strength_a, n);
  const std::vector<int> kb = ThinByCrowding(pb, strength_b, n);
  std::vector<Eigen::Vector2d> qa, qb;
  for (int i : ka) qa.push_back(pa[i]);
  for (int i : kb) qb.push_back(pb[i]);
  if (kept_a != nullptr) *kept_a = ka;
  if (kept_b != nullptr) *kept_b = kb;
  return SharedEdgeFraction(qa, MinimumSpanningTree(qa), qb, MinimumSpanningTree(qb), tolerance);
}

double MedianMstSimilarity(const std::vector<Eigen::Vector2d>& pa,
                           const std::vector<double>& strength_a,
                           const std::vector<Eigen::Vector2d>& pb,
                           const std::vector<double>& strength_b, double tolerance, int count,
                           int draws, double spread) {
  // Each set is cut to its strongest n; MstSimilarity() then thins the denser by crowding.
  auto score_with = [&](int n) {
    n = std::max(n, 3);
    auto head = [n](const auto& v) {
      using V = std::decay_t<decltype(v)>;
      return v.size() <= static_cast<size_t>(n) ? v : V(v.begin(), v.begin() + n);
    };
    // Strengths may be empty (all equal); keep them empty then.
    const std::vector<double> wa = strength_a.empty() ? strength_a : head(strength_a);
    const std::vector<double> wb = strength_b.empty() ? strength_b : head(strength_b);
    return MstSimilarity(head(pa), wa, head(pb), wb, tolerance);
  };
  if (draws <= 1 || !(spread > 0.0)) return score_with(count);
  // Counts above the smaller set's size would all repeat one score.
  const int top = std::min({count, static_cast<int>(pa.size()), static_cast<int>(pb.size())});
  std::vector<double> scores;
  for (int i = 0; i < draws; ++i) {
    const double f = 1.0 - spread * i / (draws - 1);
    scores.push_back(score_with(static_cast<int>(std::lround(f * top))));
  }
  std::nth_element(scores.begin(), scores.begin() + scores.size() / 2, scores.end());
  return scores[scores.size() / 2];
}

}  // namespace helimap::geomatch
