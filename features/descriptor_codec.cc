#include "features/descriptor_codec.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <regex>

#include "base/checksum.h"

namespace helimap::features {

std::string CodecOptions::EncodingName() const {
  if (is_raw()) return "raw";
  std::string name = pca ? "pca" + std::to_string(pca_dims) : "";
  if (quantize_u8) name += pca ? "_u8" : "u8";
  return name;
}

Status CodecOptions::Check() const {
  if (pca && (pca_dims < 1 || pca_dims > 4096)) {
    return Status::InvalidArgument("CodecOptions.pca_dims must be in [1, 4096]");
  }
  if (!(clip_sigma > 0)) return Status::InvalidArgument("CodecOptions.clip_sigma must be > 0");
  return Status::Ok();
}

Expected<CodecOptions> ParseCompression(const std::string& text) {
  CodecOptions o;
  if (text.empty() || text == "none" || text == "raw") return o;
  if (text == "u8") {
    o.quantize_u8 = true;
    return o;
  }
  std::smatch m;
  static const std::regex kPca("pca([0-9]{1,4})([_-]u8)?");
  if (std::regex_match(text, m, kPca)) {
    o.pca = true;
    o.pca_dims = std::stoi(m[1].str());
    o.quantize_u8 = m[2].matched;
    HELIMAP_RETURN_IF_ERROR(o.Check());
    return o;
  }
  return Status::InvalidArgument("compression '" + text +
                                 "': expected none, u8, pca<D> or pca<D>-u8 (e.g. pca32-u8)");
}

Expected<DescriptorCodec> DescriptorCodec::Train(const cv::Mat& samples,
                                                 const CodecOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  if (samples.type() != CV_32F || samples.rows < 2) {
    return Status::InvalidArgument(
        "descriptor codec: training needs at least 2 float32 descriptor rows");
  }
  DescriptorCodec c;
  c.encoding_ = options.EncodingName();
  c.input_dim_ = samples.cols;
  c.output_dim_ = samples.cols;
  c.pca_ = options.pca;
  c.quantize_ = options.quantize_u8;
  cv::Mat projected = samples;
  if (c.pca_) {
    if (options.pca_dims > samples.cols || samples.rows <= options.pca_dims) {
      return Status::InvalidArgument(
          "descriptor codec: PCA to " + std::to_string(options.pca_dims) +
          " dimensions needs more " + "than that many training rows and input dimensions (have " +
          std::to_string(samples.rows) + " x " + std::to_string(samples.cols) + ")");
    }
    // Covariance eigen-decomposition (cv::PCA): deterministic for a given sample set.
    cv::PCA pca(samples, cv::noArray(), cv::PCA::DATA_AS_ROW, options.pca_dims);
    c.mean_ = pca.mean.clone();
    c.basis_ = pca.eigenvectors.clone();
    // Fix the sign of every axis (largest-magnitude component positive) so that retraining on the
    // same data gives byte-identical codebooks whatever LAPACK does.
    for (int r = 0; r < c.basis_.rows; ++r) {
      cv::Mat row = c.basis_.row(r);
      double mn, mx;
      cv::minMaxLoc(row, &mn, &mx);
      if (-mn > mx) row *= -1;
    }
    c.output_dim_ = options.pca_dims;
    cv::Mat centered;
    cv::subtract(samples, cv::repeat(c.mean_, samples.rows, 1), centered);
    projected = centered * c.basis_.t();
  }
  if (c.quantize_) {
    cv::Mat mean, stddev;
    c.offset_.create(1, c.output_dim_, CV_32F);
    double max_sigma = 0;
    std::vector<double> means(c.output_dim_);
    for (int d = 0; d < c.output_dim_; ++d) {
      cv::meanStdDev(projected.col(d), mean, stddev);
      means[d] = mean.at<double>(0);
      max_sigma = std::max(max_sigma, stddev.at<double>(0));
    }
    if (!(max_sigma > 0)) max_sigma = 1e-6;
    const double half_range = options.clip_sigma * max_sigma;
    c.step_ = static_cast<float>(2 * half_range / 255.0);
    for (int d = 0; d < c.output_dim_; ++d) {
      c.offset_.at<float>(d) = static_cast<float>(means[d] - half_range);
    }
  }
  return c;
}

Expected<cv::Mat> DescriptorCodec::Encode(const cv::Mat& descriptors) const {
  if (descriptors.type() != CV_32F || descriptors.cols != input_dim_) {
    return Status::InvalidArgument("descriptor codec '" + encoding_ +
                                   "': expected float32 rows of " + std::to_string(input_dim_) +
                                   " values");
  }
  cv::Mat y = descriptors;
  if (pca_) {
    cv::Mat centered;
    cv::subtract(descriptors, cv::repeat(mean_, descriptors.rows, 1), centered);
    y = centered * basis_.t();
  }
  if (!quantize_) return cv::Mat(y.clone());
  cv::Mat out(y.rows, output_dim_, CV_8U);
  const float inv = 1.0f / step_;
  for (int r = 0; r < y.rows; ++r) {
    const float* in = y.ptr<float>(r);
    uint8_t* o = out.ptr<uint8_t>(r);
    for (int d = 0; d < output_dim_; ++d) {
      const float q = std::nearbyint((in[d] - offset_.at<float>(d)) * inv);
      o[d] = static_cast<uint8_t>(std::clamp(q, 0.0f, 255.0f));
    }
  }
  return out;
}

namespace {
void PutU32(std::vector<uint8_t>* b, uint32_t v) {
  const size_t n = b->size();
  b->resize(n + 4);
  std::memcpy(b->data() + n, &v, 4);
}
void PutFloats(std::vector<uint8_t>* b, const cv::Mat& m) {
  const cv::Mat c = m.isContinuous() ? m : m.clone();
  const size_t n = b->size(), bytes = c.total() * sizeof(float);
  b->resize(n + bytes);
  std::memcpy(b->data() + n, c.ptr<float>(), bytes);
}
}  // namespace

std::vector<uint8_t> DescriptorCodec::SerializeCodebook() const {
  std::vector<uint8_t> b;
  if (!pca_ && !quantize_) return b;
  b.resize(4);
  std::memcpy(b.data(), "HCB1", 4);
  PutU32(&b, static_cast<uint32_t>(input_dim_));
  PutU32(&b, static_cast<uint32_t>(output_dim_));
  PutU32(&b, (pca_ ? 1u : 0u) | (quantize_ ? 2u : 0u));
  if (pca_) {
    PutFloats(&b, mean_);
    PutFloats(&b, basis_);
  }
  if (quantize_) {
    const size_t n = b.size();
    b.resize(n + 4);
    std::memcpy(b.data() + n, &step_, 4);
    PutFloats(&b, offset_);
  }
  const uint64_t h = Xxh3_64(b.data(), b.size());
  const size_t n = b.size();
  b.resize(n + 8);
  std::memcpy(b.data() + n, &h, 8);
  return b;
}

Expected<DescriptorCodec> DescriptorCodec::Load(const std::string& encoding, const uint8_t* data,
                                                size_t size) {
  HELIMAP_ASSIGN_OR_RETURN(CodecOptions o, ParseCompression(encoding));
  DescriptorCodec c;
  c.encoding_ = o.EncodingName();
  if (c.encoding_ != encoding) {
    return Status::InvalidArgument("descriptor encoding '" + encoding + "' is not canonical");
  }
  c.pca_ = o.pca;
  c.quantize_ = o.quantize_u8;
  if (o.is_raw()) return c;
  const std::string what = "descriptor codebook ('" + encoding + "')";
  if (size < 24 || std::memcmp(data, "HCB1", 4) != 0) {
    return Status::Corruption(what + ": bad magic or truncated");
  }
  uint64_t stored;
  std::memcpy(&stored, data + size - 8, 8);
  if (Xxh3_64(data, size - 8) != stored) return Status::Corruption(what + ": checksum mismatch");
  uint32_t in_dim, out_dim, flags;
  std::memcpy(&in_dim, data + 4, 4);
  std::memcpy(&out_dim, data + 8, 4);
  std::memcpy(&flags, data + 12, 4);
  if (flags != ((c.pca_ ? 1u : 0u) | (c.quantize_ ? 2u : 0u)) || in_dim == 0 || in_dim > 65536 ||
      out_dim == 0 || out_dim > in_dim || (!c.pca_ && out_dim != in_dim) ||
      (c.pca_ && out_dim != static_cast<uint32_t>(o.pca_dims))) {
    return Status::Corruption(what + ": dimensions or flags do not match the encoding");
  }
  const uint64_t expected = 16 + (c.pca_ ? 4ull * in_dim * (1ull + out_dim) : 0) +
                            (c.quantize_ ? 4ull + 4ull * out_dim : 0) + 8;
  if (expected != size) {
    return Status::Corruption(what + ": " + std::to_string(size) + " bytes, expected " +
                              std::to_string(expected));
  }
  c.input_dim_ = static_cast<int>(in_dim);
  c.output_dim_ = static_cast<int>(out_dim);
  const uint8_t* p = data + 16;
  if (c.pca_) {
    c.mean_.create(1, c.input_dim_, CV_32F);
    std::memcpy(c.mean_.ptr<float>(), p, 4ull * in_dim);
    p += 4ull * in_dim;
    c.basis_.create(c.output_dim_, c.input_dim_, CV_32F);
    std::memcpy(c.basis_.ptr<float>(), p, 4ull * in_dim * out_dim);
    p += 4ull * in_dim * out_dim;
  }
  if (c.quantize_) {
    std::memcpy(&c.step_, p, 4);
    p += 4;
    if (!(c.step_ > 0) || !std::isfinite(c.step_)) {
      return Status::Corruption(what + ": quantization step is not positive");
    }
    c.offset_.create(1, c.output_dim_, CV_32F);
    std::memcpy(c.offset_.ptr<float>(), p, 4ull * out_dim);
  }
  return c;
}

}  // namespace helimap::features
