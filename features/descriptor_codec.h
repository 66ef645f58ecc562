// Descriptor compression for tile search data: PCA to fewer dimensions, 8-bit scalar quantization
// or product quantization, with the codebook stored in each tile (featuredb::Tile::codebook).
//
// Encodings (the name is stored in Tile::descriptor_encoding):
//   "raw"          rows as in FeatureConfig (float32, uint8 or binary); empty codebook.
//   "u8"           float32 rows quantized to uint8: y = clamp(round((x - offset_d) / step), 0, 255)
//                  with one `step` for all dimensions (so L2 distances stay proportional) and a
//                  per-dimension offset.
//   "pca<D>"       float32 rows projected on the first D principal axes: y = B (x - mean), float32.
//   "pca<D>_u8"    the PCA projection, then the "u8" quantization of the projected values.
//   "pq<M>"        product quantization (Jegou, Douze, Schmid, "Product quantization for nearest
//                  neighbor search", TPAMI 2011): the row is cut into M contiguous sub-vectors of
//                  input_dim / M values; each is replaced by the index (one byte) of its nearest
//                  centroid among K <= 256 learnt by k-means on that sub-space. M bytes per row.
//   "pca<D>_pq<M>" the PCA projection with its axes regrouped by eigenvalue allocation (Ge, He, Ke,
//                  Sun, "Optimized product quantization", CVPR 2013, Sec. 3.2: greedily give each
//                  axis, by decreasing variance, to the non-full sub-space with the smallest
//                  variance so far, so that the sub-spaces carry balanced variance), then PQ.
// Scalar encodings are indexed with L2 (features::Matcher, kFlannKdTree); a rover encodes its query
// descriptors with the same codec (Load() + Encode()) before searching. PQ codes are searched by
// asymmetric distance computation instead (features/pq_search.h): the float query (Project()) is
// compared with the centroids once, and the distance to a code is a sum of M table look-ups.
//
// Codebook bytes (little-endian), for every encoding but "raw":
//   char magic[4] = "HCB1"; uint32 input_dim; uint32 output_dim; uint32 flags (bit 0: PCA,
//   bit 1: u8, bit 2: PQ); if PCA: float32 mean[input_dim], float32 basis[output_dim][input_dim]
//   (row-major); if u8: float32 step, float32 offset[output_dim]; if PQ: uint32 M, uint32 K,
//   float32 centroids[M][K][output_dim / M], float32 mean_residual_sq (mean over the training rows
//   of the squared norm outside the PCA sub-space; 0 without PCA), float32 mean_distortion_sq
//   (mean squared PQ reconstruction error of the training rows); uint64 XXH3-64 of all preceding
//   bytes.
// output_dim is the projected dimension (D for PCA, else input_dim); with PQ, M divides it.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap::features {

// How tile search descriptors are compressed.
struct CodecOptions {
  bool pca = false;          // Project on the leading principal axes.
  int pca_dims = 32;         // Output dimensions of the PCA; 1..input dimension.
  bool quantize_u8 = false;  // Quantize (after PCA, if any) to one byte per dimension.
  // Product quantization with this many sub-quantizers (bytes per row), after PCA if any; 0 = off.
  // Must divide the (projected) dimension; excludes quantize_u8.
  int pq_subquantizers = 0;
  int pq_centroids = 256;            // Centroids per sub-quantizer, 2..256.
  int pq_iterations = 25;            // Lloyd iterations of each sub-space's k-means, >= 1.
  int pq_max_training_rows = 16384;  // k-means trains on at most this many rows (evenly spaced).
  uint64_t pq_seed = 0;              // Seed of the k-means++ initialization.
  // Quantization range: per dimension, [mean - clip_sigma*max_sigma, mean + clip_sigma*max_sigma]
  // with max_sigma the largest standard deviation over dimensions; values outside are clipped.
  double clip_sigma = 4.0;

  // True when the descriptors are stored as they are ("raw").
  bool is_raw() const { return !pca && !quantize_u8 && pq_subquantizers == 0; }
  // The encoding name this configuration produces, e.g. "pca32_u8", "pca32_pq16".
  std::string EncodingName() const;
  // Rejects pca_dims < 1 or > 4096, clip_sigma <= 0, pq_subquantizers < 0 or > 4096, PQ together
  // with u8, pq_centroids outside [2, 256], pq_iterations < 1 and pq_max_training_rows < 2,
  // naming the field.
  Status Check() const;
};

// Parses "none"/"raw", "u8", "pca<D>", "pca<D>_u8" / "pca<D>-u8", "pq<M>", "pca<D>_pq<M>" /
// "pca<D>-pq<M>" into options; InvalidArgument otherwise.
Expected<CodecOptions> ParseCompression(const std::string& text);

// A trained (or loaded) codec. Immutable; thread-safe.
class DescriptorCodec {
 public:
  // Trains on `samples` (CV_32F, one descriptor per row, at least 2 rows; with PCA at least
  // pca_dims + 1 rows). Deterministic: the same samples and options give the same codebook bytes
  // (PQ k-means runs one sub-space per thread, each with its own seeded generator). With PQ and
  // fewer distinct training rows than pq_centroids, K is the number of training rows used.
  static Expected<DescriptorCodec> Train(const cv::Mat& samples, const CodecOptions& options);
  // Rebuilds a codec from a stored encoding name and codebook; Corruption for a damaged codebook
  // (bad magic, sizes or checksum), InvalidArgument for an unknown encoding name.
  static Expected<DescriptorCodec> Load(const std::string& encoding, const uint8_t* codebook,
                                        size_t codebook_size);

  // Encodes rows of `descriptors` (CV_32F, input_dim columns): CV_32F for "pca<D>", CV_8U for
  // quantized encodings (output_dim columns for u8, M columns of centroid indices for PQ).
  Expected<cv::Mat> Encode(const cv::Mat& descriptors) const;
  // The float values the last stage quantizes: rows of `descriptors` (CV_32F, input_dim columns)
  // after the PCA projection (a copy of them without PCA); CV_32F, output_dim columns. ADC search
  // compares these with the PQ centroids.
  // When `residual_sq` is not null it receives, per row, the squared norm of the part of the
  // centred row that the PCA drops (zeros without PCA).
  Expected<cv::Mat> Project(const cv::Mat& descriptors,
                            std::vector<float>* residual_sq = nullptr) const;
  // Reconstructs Project()'s values from encoded rows (the output of Encode()): the identity for
  // float encodings, step * q + offset for u8, the concatenated centroids for PQ. InvalidArgument
  // for a matrix of the wrong type or width, or a PQ code >= K.
  Expected<cv::Mat> Decode(const cv::Mat& encoded) const;
  // The codebook bytes (layout in the header comment).
  std::vector<uint8_t> SerializeCodebook() const;

  const std::string& encoding() const { return encoding_; }
  int input_dim() const { return input_dim_; }
  int output_dim() const { return output_dim_; }
  // Bytes of one encoded row.
  size_t EncodedRowBytes() const {
    return pq_m_ > 0 ? static_cast<size_t>(pq_m_) : output_dim_ * (quantize_ ? 1 : 4);
  }
  // True for byte encodings (u8 and PQ): Encode() returns CV_8U rows.
  bool quantized() const { return quantize_ || pq_m_ > 0; }
  // True for PQ encodings, whose codes are searched by ADC (features/pq_search.h), not by L2.
  bool product_quantized() const { return pq_m_ > 0; }
  // PQ: sub-quantizers M (= bytes per row), centroids per sub-quantizer K, sub-vector length.
  int pq_subquantizers() const { return pq_m_; }
  int pq_centroids() const { return pq_k_; }
  int pq_subvector_dim() const { return pq_m_ > 0 ? output_dim_ / pq_m_ : 0; }
  // PQ: centroid k of sub-quantizer m, pq_subvector_dim() floats; requires m < M, k < K.
  const float* pq_centroid(int m, int k) const { return pq_centroids_.ptr<float>(m * pq_k_ + k); }
  // PQ: mean over the training rows of the squared norm the PCA drops (0 without PCA), and of
  // the squared PQ reconstruction error; the two terms of an unbiased full-space distance
  // estimate (features/pq_search.h).
  float pq_mean_residual_sq() const { return pq_mean_residual_sq_; }
  float pq_mean_distortion_sq() const { return pq_mean_distortion_sq_; }

 private:
  // Learns the PQ centroids of `projected` (rows after PCA) into pq_centroids_.
  Status TrainProductQuantizer(const cv::Mat& projected, const CodecOptions& options);

  std::string encoding_;
  int input_dim_ = 0, output_dim_ = 0;
  bool pca_ = false, quantize_ = false;
  cv::Mat mean_;   // 1 x input_dim CV_32F.
  cv::Mat basis_;  // output_dim x input_dim CV_32F.
  float step_ = 1.0f;
  cv::Mat offset_;  // 1 x output_dim CV_32F.
  int pq_m_ = 0, pq_k_ = 0;
  cv::Mat pq_centroids_;  // (M * K) x (output_dim / M) CV_32F; row m * K + k.
  float pq_mean_residual_sq_ = 0.0f, pq_mean_distortion_sq_ = 0.0f;
};

}  // namespace helimap::features
