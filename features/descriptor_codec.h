// Descriptor compression for tile search data: PCA to fewer dimensions and/or 8-bit scalar
// quantization, with the codebook stored in each tile (featuredb::Tile::codebook).
//
// Encodings (the name is stored in Tile::descriptor_encoding):
//   "raw"          rows as in FeatureConfig (float32, uint8 or binary); empty codebook.
//   "u8"           float32 rows quantized to uint8: y = clamp(round((x - offset_d) / step), 0, 255)
//                  with one `step` for all dimensions (so L2 distances stay proportional) and a
//                  per-dimension offset.
//   "pca<D>"       float32 rows projected on the first D principal axes: y = B (x - mean), float32.
//   "pca<D>_u8"    the PCA projection, then the "u8" quantization of the projected values.
// Search data encoded like this is indexed with L2 (features::Matcher, kFlannKdTree); a rover
// encodes its query descriptors with the same codec (Load() + Encode()) before searching.
//
// Codebook bytes (little-endian), for every encoding but "raw":
//   char magic[4] = "HCB1"; uint32 input_dim; uint32 output_dim; uint32 flags (bit 0: PCA,
//   bit 1: u8); if PCA: float32 mean[input_dim], float32 basis[output_dim][input_dim] (row-major);
//   if u8: float32 step, float32 offset[output_dim]; uint64 XXH3-64 of all preceding bytes.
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
  // Quantization range: per dimension, [mean - clip_sigma*max_sigma, mean + clip_sigma*max_sigma]
  // with max_sigma the largest standard deviation over dimensions; values outside are clipped.
  double clip_sigma = 4.0;

  // True when the descriptors are stored as they are ("raw").
  bool is_raw() const { return !pca && !quantize_u8; }
  // The encoding name this configuration produces, e.g. "pca32_u8".
  std::string EncodingName() const;
  // Rejects pca_dims < 1 or > 4096 and clip_sigma <= 0, naming the field.
  Status Check() const;
};

// Parses "none"/"raw", "u8", "pca<D>", "pca<D>_u8" / "pca<D>-u8" into options; InvalidArgument
// otherwise.
Expected<CodecOptions> ParseCompression(const std::string& text);

// A trained (or loaded) codec. Immutable; thread-safe.
class DescriptorCodec {
 public:
  // Trains on `samples` (CV_32F, one descriptor per row, at least 2 rows; with PCA at least
  // pca_dims + 1 rows). Deterministic.
  static Expected<DescriptorCodec> Train(const cv::Mat& samples, const CodecOptions& options);
  // Rebuilds a codec from a stored encoding name and codebook; Corruption for a damaged codebook
  // (bad magic, sizes or checksum), InvalidArgument for an unknown encoding name.
  static Expected<DescriptorCodec> Load(const std::string& encoding, const uint8_t* codebook,
                                        size_t codebook_size);

  // Encodes rows of `descriptors` (CV_32F, input_dim columns): CV_32F for "pca<D>", CV_8U for
  // quantized encodings.
  Expected<cv::Mat> Encode(const cv::Mat& descriptors) const;
  // The codebook bytes (layout in the header comment).
  std::vector<uint8_t> SerializeCodebook() const;

  const std::string& encoding() const { return encoding_; }
  int input_dim() const { return input_dim_; }
  int output_dim() const { return output_dim_; }
  // Bytes of one encoded row.
  size_t EncodedRowBytes() const { return output_dim_ * (quantize_ ? 1 : 4); }
  bool quantized() const { return quantize_; }

 private:
  std::string encoding_;
  int input_dim_ = 0, output_dim_ = 0;
  bool pca_ = false, quantize_ = false;
  cv::Mat mean_;   // 1 x input_dim CV_32F.
  cv::Mat basis_;  // output_dim x input_dim CV_32F.
  float step_ = 1.0f;
  cv::Mat offset_;  // 1 x output_dim CV_32F.
};

}  // namespace helimap::features
