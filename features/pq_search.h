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
// With PCA, distances are measured in the projected space: the query's component outside the PCA
// sub-space adds the same constant to every squared distance of that query and is left out, so the
// reported distance is sqrt(sum_m table[m][i_m]).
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

// An ADC searcher over one set of PQ codes (e.g. one tile). Immutable after Create(); const
// methods are thread-safe. Holds a copy of the codes (M bytes per row) and of the codec.
class PqSearcher {
 public:
  // Validates and copies `codes` (num_codes x codec.pq_subquantizers() bytes, row-major, as
  // Encode() writes them). InvalidArgument when the codec is not a PQ codec; Corruption when the
  // byte count is not a whole number of rows or a code is >= the codec's K.
  static Expected<PqSearcher> Create(const DescriptorCodec& codec, const uint8_t* codes,
                                     size_t codes_size);

  // Up to `k` (>= 1) nearest codes of every query row (CV_32F, codec.input_dim() columns: raw
  // query descriptors, projected here), closest first; ties go to the lower row. Distances are
  // Euclidean in the codec's projected space (see the header comment). Deterministic, parallel
  // over queries. InvalidArgument for a wrong matrix or k < 1.
  Expected<std::vector<std::vector<Neighbor>>> KnnSearch(const cv::Mat& queries, int k) const;

  // The filtered matches of Matcher::Match() (ratio test, min-distance filter, cross check) on ADC
  // distances, one per surviving query, in query order (queryIdx = query row, trainIdx = code
  // row). The cross check keeps a match when the query is the nearest of all queries to the
  // code's reconstruction, by the same distance. The index fields of `options` are ignored;
  // InvalidArgument when options.Check() fails. `stats` may be null.
  Expected<std::vector<cv::DMatch>> Match(const cv::Mat& queries, const MatcherOptions& options,
                                          MatchStats* stats = nullptr) const;

  // Number of codes (train rows).
  int size() const { return num_codes_; }
  const DescriptorCodec& codec() const { return codec_; }

 private:
  DescriptorCodec codec_;
  std::vector<uint8_t> codes_;
  int num_codes_ = 0;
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
