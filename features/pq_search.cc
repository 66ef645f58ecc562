#include "features/pq_search.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/core/utility.hpp>

namespace helimap::features {

Expected<PqSearcher> PqSearcher::Create(const DescriptorCodec& codec, const uint8_t* codes,
                                        size_t codes_size, const PqSearchOptions& options) {
  if (!codec.product_quantized()) {
    return Status::InvalidArgument("PQ search: encoding '" + codec.encoding() +
                                   "' is not a product quantization");
  }
  const size_t m = static_cast<size_t>(codec.pq_subquantizers());
  if (codes_size % m != 0 ||
      codes_size / m > static_cast<size_t>(std::numeric_limits<int>::max())) {
    return Status::Corruption("PQ search: " + std::to_string(codes_size) + " code bytes are not " +
                              "a whole number of " + std::to_string(m) + "-byte rows");
  }
  if (codes_size > 0 && codes == nullptr) {
    return Status::InvalidArgument("PQ search: null codes");
  }
  const int k = codec.pq_centroids();
  for (size_t i = 0; i < codes_size; ++i) {
    if (codes[i] >= k) {
      return Status::Corruption("PQ search: row " + std::to_string(i / m) + " has code " +
                                std::to_string(codes[i]) + " >= " + std::to_string(k) +
                                " centroids (damaged tile search data)");
    }
  }
  PqSearcher s;
  s.codec_ = codec;
  s.codes_.assign(codes, codes + codes_size);
  s.num_codes_ = static_cast<int>(codes_size / m);
  s.options_ = options;
  return s;
}

Expected<std::vector<std::vector<Neighbor>>> PqSearcher::KnnSearch(const cv::Mat& queries,
                                                                   int k) const {
  return Search(queries, k, options_.distance == PqDistance::kFullSpaceEstimate);
}

bool PqSearcher::PassesRatioTest(float d1, float d2, double ratio) const {
  if (!options_.ratio_test_correction) {
    return static_cast<double>(d1) < ratio * static_cast<double>(d2);
  }
  // Equal distances (e.g. identical codes) are ambiguous whatever the correction says.
  if (!(d1 < d2)) return false;
  const double xi = codec_.pq_mean_distortion_sq();
  const double a = std::max(static_cast<double>(d1) * d1 - xi, 0.0);
  const double b = static_cast<double>(d2) * d2 + xi;
  return std::sqrt(a) < ratio * std::sqrt(b);
}

Expected<std::vector<std::vector<Neighbor>>> PqSearcher::Search(const cv::Mat& queries, int k,
                                                                bool full) const {
  if (k < 1) return Status::InvalidArgument("PQ search: k must be >= 1");
  std::vector<float> residual_sq;
  HELIMAP_ASSIGN_OR_RETURN(const cv::Mat projected, codec_.Project(queries, &residual_sq));
  const float database_terms = codec_.pq_mean_residual_sq() + codec_.pq_mean_distortion_sq();
  const int m = codec_.pq_subquantizers(), kc = codec_.pq_centroids();
  const int sub = codec_.pq_subvector_dim();
  const int keep = std::min(k, num_codes_);
  std::vector<std::vector<Neighbor>> out(static_cast<size_t>(queries.rows));
  cv::parallel_for_(cv::Range(0, queries.rows), [&](const cv::Range& range) {
    std::vector<float> table(static_cast<size_t>(m) * kc);
    std::vector<std::pair<float, int>> best;
    for (int q = range.start; q < range.end; ++q) {
      // Eq. 13: d(x, y)^2 = sum_j d(u_j(x), q_j(u_j(y)))^2; the per-sub-space terms are tabulated.
      const float* x = projected.ptr<float>(q);
      for (int j = 0; j < m; ++j) {
        for (int c = 0; c < kc; ++c) {
          const float* ctr = codec_.pq_centroid(j, c);
          float s = 0;
          for (int d = 0; d < sub; ++d) {
            const float diff = x[j * sub + d] - ctr[d];
            s += diff * diff;
          }
          table[static_cast<size_t>(j) * kc + c] = s;
        }
      }
      // Exhaustive scan keeping the `keep` smallest (distance, row) pairs in a sorted buffer.
      best.clear();
      const uint8_t* code = codes_.data();
      for (int i = 0; i < num_codes_; ++i, code += m) {
        float s = 0;
        for (int j = 0; j < m; ++j) s += table[static_cast<size_t>(j) * kc + code[j]];
        if (static_cast<int>(best.size()) == keep && !(s < best.back().first)) continue;
        const std::pair<float, int> item(s, i);
        auto at = std::upper_bound(best.begin(), best.end(), item);
        best.insert(at, item);
        if (static_cast<int>(best.size()) > keep) best.pop_back();
      }
      std::vector<Neighbor>& n = out[static_cast<size_t>(q)];
      n.reserve(best.size());
      const float offset = full ? residual_sq[q] + database_terms : 0.0f;
      for (const auto& [d2, row] : best) {
        n.push_back({row, std::sqrt(std::max(d2 + offset, 0.0f))});
      }
    }
  });
  return out;
}

Expected<std::vector<cv::DMatch>> PqSearcher::Match(const cv::Mat& queries, const MatcherOptions& o,
                                                    MatchStats* stats) const {
  HELIMAP_RETURN_IF_ERROR(o.Check());
  // Ratios are tested on reconstruction distances; reported distances follow options_.distance.
  HELIMAP_ASSIGN_OR_RETURN(const auto recon, Search(queries, o.ratio_test ? 2 : 1, false));
  const bool full = options_.distance == PqDistance::kFullSpaceEstimate;
  std::vector<float> residual_sq;
  HELIMAP_ASSIGN_OR_RETURN(const cv::Mat projected, codec_.Project(queries, &residual_sq));
  auto knn = recon;
  if (full) {
    const float database_terms = codec_.pq_mean_residual_sq() + codec_.pq_mean_distortion_sq();
    for (size_t q = 0; q < knn.size(); ++q) {
      for (Neighbor& n : knn[q]) {
        n.distance = std::sqrt(n.distance * n.distance + residual_sq[q] + database_terms);
      }
    }
  }
  MatchStats s;
  std::vector<cv::DMatch> matches = FilterNeighbors(
      knn, o,
      [&](size_t q) {
        return PassesRatioTest(recon[q][0].distance, recon[q][1].distance, o.ratio);
      },
      &s);
  if (o.cross_check && !matches.empty()) {
    // The nearest query of each matched code, by the same distance (the per-query residual term
    // matters here; the database terms are common to all queries).
    const int m = codec_.pq_subquantizers();
    std::vector<cv::DMatch> mutual;
    for (const cv::DMatch& match : matches) {
      const cv::Mat code(
          1, m, CV_8U,
          const_cast<uint8_t*>(codes_.data()) + static_cast<size_t>(match.trainIdx) * m);
      HELIMAP_ASSIGN_OR_RETURN(const cv::Mat y, codec_.Decode(code));
      int best = -1;
      double best_d = std::numeric_limits<double>::infinity();
      for (int q = 0; q < projected.rows; ++q) {
        const double d =
            cv::norm(projected.row(q), y, cv::NORM_L2SQR) + (full ? residual_sq[q] : 0);
        if (d < best_d) {
          best_d = d;
          best = q;
        }
      }
      if (best == match.queryIdx) mutual.push_back(match);
    }
    matches = std::move(mutual);
  }
  s.num_after_cross_check = static_cast<int>(matches.size());
  if (stats != nullptr) *stats = s;
  return matches;
}

Expected<std::vector<std::vector<Neighbor>>> PqKnnSearch(const std::string& encoding,
                                                         const uint8_t* codebook,
                                                         size_t codebook_size, const uint8_t* codes,
                                                         size_t codes_size, const cv::Mat& queries,
                                                         int k) {
  HELIMAP_ASSIGN_OR_RETURN(DescriptorCodec codec,
                           DescriptorCodec::Load(encoding, codebook, codebook_size));
  HELIMAP_ASSIGN_OR_RETURN(PqSearcher searcher, PqSearcher::Create(codec, codes, codes_size));
  return searcher.KnnSearch(queries, k);
}

}  // namespace helimap::features
