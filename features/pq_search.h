// Nearest-neighbour search over product-quantized descriptors by asymmetric distance computation
// (ADC; Jegou, Douze, Schmid, "Product quantization for nearest neighbor search", TPAMI 2011,
// Sec. III-A, Eq. 13).
//
// A tile whose descriptor_encoding is "pq<M>" or "pca<D>_pq<M>" stores, per landmark, M bytes:
// the indices of the nearest of K centroids in each of M sub-spaces (features/descriptor_codec.h;
// the codebook with the centroids travels in the tile). The query is not quantized: it is
// projected (PCA, if the codec has one) and, for each sub-space m and centroid k, the squared
// distance ||q_m - c_{m,k}||^2 is tabulated once (M x K floats). The squared distance to a code
// (i_1..i_M) is then sum_m table[m][i_m], M look-ups per landmark, which is exact for the
// reconstruction y = (c_{1,i_1}, ..., c_{M,i_M}) and needs no index bytes beyond the codes. The
// search is exhaustive over the codes (a tile holds thousands of landmarks, not millions), so the
// neighbours are the exact k nearest reconstructions.
//
// Reported distances (PqSearchOptions::distance). kReconstruction (default): sqrt(sum_m
// table[m][i_m]), the exact distance to the reconstruction in the projected space.
// kFullSpaceEstimate: an estimate of the distance to the original, unquantized descriptor in the
// full input space, d^2 ~ sum_m table[m][i_m] + r(x) + E[r(y)] + E[xi(y)], with r(x) the squared
// norm of the query outside the PCA sub-space (exact, per query), E[r(y)] the mean of the same
// over the codec's training rows and E[xi(y)] their mean squared PQ error (Jegou et al., Sec.
// III-D, one mean for all cells; both means are stored in the codebook). Those terms are the same
// for every code of a query: neighbours and their order do not depend on the choice.
//
// Lowe's ratio test on ADC distances. The reconstruction distance is biased in opposite ways for
// the two neighbours the test compares: when the query x is a noisy view of the nearest code's
// source y1, ||x - q(y1)||^2 ~ ||x - y1||^2 + xi (the quantization error adds to the noise);
// for an unrelated second neighbour, ||x - q(y2)||^2 ~ ||x - y2||^2 - xi on average (q(y2) is
// the mean of its cell). Both push d1/d2 towards 1, so a threshold tuned on raw descriptors
// rejects many correct matches. Match() therefore tests, under the hypothesis it is deciding
// ("the first is the match, the second is not"), the corrected estimates
//   sqrt(max(d1^2 - xi, 0)) < ratio * sqrt(d2^2 + xi),   xi = E[xi(y)] of the codec,
// on reconstruction distances (PqSearchOptions::ratio_test_correction, on by default).
// bench/tiler/recall_bench.cc measures the effect on real SURF matches (docs/tiler.md): the
// geometrically correct matches kept relative to raw descriptors go from 98.4% to 102.8% for
// pq32 and from 90.1% to 93.8% for pca32_pq16; with coarse codes (pq16, 4-d sub-vectors) the
// correction also admits many wrong matches (precision 0.81 against 0.94 raw).
#pragma once

#include <cstddef>
#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "features/descriptor_codec.h"
#include "features/matcher.h"

namespace helimap::features {

// Which distance KnnSearch() and Match() report (see the header comment).
enum class PqDistance {
  kReconstruction,     // To the code's reconstruction, in the codec's projected space.
  kFullSpaceEstimate,  // Estimated distance to the unquantized descriptor, in the input space.
};

// How a PqSearcher reports distances and tests ratios.
struct PqSearchOptions {
  PqDistance distance = PqDistance::kReconstruction;  // Distances KnnSearch()/Match() report.
  // Match(): ratio test on distortion-corrected estimates (header comment) rather than on the raw
  // reconstruction distances.
  bool ratio_test_correction = true;
};

// An ADC searcher over one set of PQ codes (e.g. one tile). Immutable after Create(); const
// methods are thread-safe. Holds a copy of the codes (M bytes per row) and of the codec.
class PqSearcher {
 public:
  // Validates and copies `codes` (num_codes x codec.pq_subquantizers() bytes, row-major, as
  // Encode() writes them). InvalidArgument when the codec is not a PQ codec; Corruption when the
  // byte count is not a whole number of rows or a code is >= the codec's K.
  static Expected<PqSearcher> Create(const DescriptorCodec& codec, const uint8_t* codes,
                                     size_t codes_size,
                                     const PqSearchOptions& options = PqSearchOptions());

  // Up to `k` (>= 1) nearest codes of every query row (CV_32F, codec.input_dim() columns: raw
  // query descriptors, projected here), closest first; ties go to the lower row. Distances as
  // chosen at Create() (see the header comment). Deterministic, parallel over queries.
  // InvalidArgument for a wrong matrix or k < 1.
  Expected<std::vector<std::vector<Neighbor>>> KnnSearch(const cv::Mat& queries, int k) const;

  // The filtered matches of Matcher::Match() (ratio test as PassesRatioTest(), min-distance
  // filter, cross check) on ADC distances, one per surviving query, in query order (queryIdx =
  // query row, trainIdx = code row, distance as KnnSearch()). The cross check keeps a match when
  // the query is the nearest of all queries to the code's reconstruction, by the same distance.
  // The index fields of `options` are ignored; InvalidArgument when options.Check() fails.
  // `stats` may be null.
  Expected<std::vector<cv::DMatch>> Match(const cv::Mat& queries, const MatcherOptions& options,
                                          MatchStats* stats = nullptr) const;

  // Lowe's ratio test between the nearest and second-nearest reconstruction distances d1 <= d2
  // (PqDistance::kReconstruction, e.g. merged over several tiles with the same codec): with
  // ratio_test_correction, on the corrected estimates of the header comment and only when
  // d1 < d2 (a tie, such as two identical codes, is ambiguous), else d1 < ratio * d2.
  bool PassesRatioTest(float d1, float d2, double ratio) const;

  // Number of codes (train rows).
  int size() const { return num_codes_; }
  const DescriptorCodec& codec() const { return codec_; }

 private:
  // KnnSearch() with the distance kind explicit (`full`: kFullSpaceEstimate).
  Expected<std::vector<std::vector<Neighbor>>> Search(const cv::Mat& queries, int k,
                                                      bool full) const;

  DescriptorCodec codec_;
  std::vector<uint8_t> codes_;
  int num_codes_ = 0;
  PqSearchOptions options_;
};

// One-call form for a tile: loads the codec from the tile's `encoding` and `codebook`
// (DescriptorCodec::Load), wraps `codes` (the tile's search_descriptors) and returns the `k`
// nearest neighbours of every query row (raw float descriptors). Errors as Load() and Create().
Expected<std::vector<std::vector<Neighbor>>> PqKnnSearch(const std::string& encoding,
                                                         const uint8_t* codebook,
                                                         size_t codebook_size, const uint8_t* codes,
                                                         size_t codes_size, const cv::Mat& queries,
                                                         int k);

}  // namespace helimap::features
