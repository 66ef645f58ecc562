#include "features/descriptor_codec.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numeric>
#include <opencv2/core/utility.hpp>
#include <random>
#include <regex>

#include "base/checksum.h"

namespace helimap::features {

std::string CodecOptions::EncodingName() const {
  if (is_raw()) return "raw";
  std::string name = pca ? "pca" + std::to_string(pca_dims) : "";
  if (quantize_u8) name += pca ? "_u8" : "u8";
  if (pq_subquantizers > 0) name += (pca ? "_pq" : "pq") + std::to_string(pq_subquantizers);
  return name;
}

Status CodecOptions::Check() const {
  if (pca && (pca_dims < 1 || pca_dims > 4096)) {
    return Status::InvalidArgument("CodecOptions.pca_dims must be in [1, 4096]");
  }
  if (!(clip_sigma > 0)) return Status::InvalidArgument("CodecOptions.clip_sigma must be > 0");
  if (pq_subquantizers < 0 || pq_subquantizers > 4096) {
    return Status::InvalidArgument("CodecOptions.pq_subquantizers must be in [0, 4096]");
  }
  if (pq_subquantizers > 0 && quantize_u8) {
    return Status::InvalidArgument(
        "CodecOptions.pq_subquantizers and quantize_u8 exclude each other");
  }
  if (pq_centroids < 2 || pq_centroids > 256) {
    return Status::InvalidArgument("CodecOptions.pq_centroids must be in [2, 256]");
  }
  if (pq_iterations < 1) return Status::InvalidArgument("CodecOptions.pq_iterations must be >= 1");
  if (pq_max_training_rows < 2) {
    return Status::InvalidArgument("CodecOptions.pq_max_training_rows must be >= 2");
  }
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
  static const std::regex kPq("pq([0-9]{1,4})");
  if (std::regex_match(text, m, kPq)) {
    o.pq_subquantizers = std::stoi(m[1].str());
    if (o.pq_subquantizers < 1) return Status::InvalidArgument("compression '" + text + "': pq0");
    HELIMAP_RETURN_IF_ERROR(o.Check());
    return o;
  }
  static const std::regex kPca("pca([0-9]{1,4})(?:([_-]u8)|[_-]pq([0-9]{1,4}))?");
  if (std::regex_match(text, m, kPca)) {
    o.pca = true;
    o.pca_dims = std::stoi(m[1].str());
    o.quantize_u8 = m[2].matched;
    if (m[3].matched) {
      o.pq_subquantizers = std::stoi(m[3].str());
      if (o.pq_subquantizers < 1) {
        return Status::InvalidArgument("compression '" + text + "': pq0");
      }
    }
    HELIMAP_RETURN_IF_ERROR(o.Check());
    return o;
  }
  return Status::InvalidArgument("compression '" + text +
                                 "': expected none, u8, pca<D>, pca<D>-u8, pq<M> or pca<D>-pq<M> "
                                 "(e.g. pca32-u8, pca32-pq16)");
}

namespace {

// Eigenvalue allocation (Ge et al., CVPR 2013, Sec. 3.2): visits the principal axes by decreasing
// variance and gives each to the not yet full sub-space with the smallest variance so far, then
// reorders the basis rows sub-space by sub-space (variance order inside each). The paper balances
// products of eigenvalues; balancing their sums (as Faiss's PCAMatrix balanced_bins does) is the
// same greedy without the log-of-small-eigenvalue pitfall (an empty bucket's product is 1, so axes
// with variance < 1 would pile into one bucket). Balanced sub-spaces share the distortion evenly.
void ReorderByEigenvalueAllocation(const cv::Mat& eigenvalues, int m, cv::Mat* basis) {
  const int d = basis->rows, per = d / m;
  std::vector<std::vector<int>> buckets(m);
  std::vector<double> variance(m, 0.0);
  for (int axis = 0; axis < d; ++axis) {
    const double ev = std::max(static_cast<double>(eigenvalues.at<float>(axis)), 0.0);
    int best = -1;
    for (int b = 0; b < m; ++b) {
      if (static_cast<int>(buckets[b].size()) == per) continue;
      if (best < 0 || variance[b] < variance[best]) best = b;
    }
    buckets[best].push_back(axis);
    variance[best] += ev;
  }
  cv::Mat reordered(basis->size(), basis->type());
  int row = 0;
  for (const auto& b : buckets) {
    for (int axis : b) basis->row(axis).copyTo(reordered.row(row++));
  }
  *basis = reordered;
}

// Uniform double in [0, 1) from a 64-bit generator, identical on every standard library (unlike
// std::uniform_real_distribution).
double Uniform01(std::mt19937_64* rng) { return static_cast<double>((*rng)() >> 11) * 0x1.0p-53; }

float SquaredDistance(const float* a, const float* b, int n) {
  float s = 0;
  for (int i = 0; i < n; ++i) {
    const float d = a[i] - b[i];
    s += d * d;
  }
  return s;
}

// k-means with k-means++ seeding (Arthur & Vassilvitskii 2007) and Lloyd iterations on the rows of
// `x` (CV_32F, contiguous). Deterministic for a given seed: ties go to the lower centroid index, an
// emptied cluster takes the row farthest from its centroid. Returns k x cols centroids.
cv::Mat KMeans(const cv::Mat& x, int k, int iterations, uint64_t seed) {
  const int n = x.rows, dim = x.cols;
  cv::Mat centres(k, dim, CV_32F);
  std::mt19937_64 rng(seed);
  std::vector<float> nearest(n, std::numeric_limits<float>::max());
  int first = static_cast<int>(Uniform01(&rng) * n);
  x.row(first).copyTo(centres.row(0));
  for (int c = 1; c < k; ++c) {
    double total = 0;
    const float* prev = centres.ptr<float>(c - 1);
    for (int i = 0; i < n; ++i) {
      nearest[i] = std::min(nearest[i], SquaredDistance(x.ptr<float>(i), prev, dim));
      total += nearest[i];
    }
    int pick = n - 1;
    if (total > 0) {
      double target = Uniform01(&rng) * total, acc = 0;
      for (int i = 0; i < n; ++i) {
        acc += nearest[i];
        if (acc > target) {
          pick = i;
          break;
        }
      }
    } else {
      pick = static_cast<int>(Uniform01(&rng) * n);
    }
    x.row(pick).copyTo(centres.row(c));
  }
  std::vector<int> assign(n, -1);
  std::vector<float> dist(n, 0);
  cv::Mat sums(k, dim, CV_64F);
  std::vector<int> counts(k);
  for (int it = 0; it < iterations; ++it) {
    bool changed = false;
    for (int i = 0; i < n; ++i) {
      const float* xi = x.ptr<float>(i);
      int best = 0;
      float best_d = SquaredDistance(xi, centres.ptr<float>(0), dim);
      for (int c = 1; c < k; ++c) {
        const float d = SquaredDistance(xi, centres.ptr<float>(c), dim);
        if (d < best_d) {
          best_d = d;
          best = c;
        }
      }
      changed |= assign[i] != best;
      assign[i] = best;
      dist[i] = best_d;
    }
    if (!changed && it > 0) break;
    sums.setTo(0);
    std::fill(counts.begin(), counts.end(), 0);
    for (int i = 0; i < n; ++i) {
      double* s = sums.ptr<double>(assign[i]);
      const float* xi = x.ptr<float>(i);
      for (int j = 0; j < dim; ++j) s[j] += xi[j];
      ++counts[assign[i]];
    }
    for (int c = 0; c < k; ++c) {
      float* ctr = centres.ptr<float>(c);
      if (counts[c] > 0) {
        const double* s = sums.ptr<double>(c);
        for (int j = 0; j < dim; ++j) ctr[j] = static_cast<float>(s[j] / counts[c]);
        continue;
      }
      // Empty cluster: move it onto the row worst served by its centroid.
      const int far = static_cast<int>(std::max_element(dist.begin(), dist.end()) - dist.begin());
      x.row(far).copyTo(centres.row(c));
      dist[far] = 0;
    }
  }
  return centres;
}

}  // namespace

Status DescriptorCodec::TrainProductQuantizer(const cv::Mat& projected,
                                              const CodecOptions& options) {
  const int m = options.pq_subquantizers;
  if (output_dim_ % m != 0) {
    return Status::InvalidArgument("descriptor codec: " + std::to_string(m) +
                                   " PQ sub-quantizers do not divide the " +
                                   std::to_string(output_dim_) + " dimensions to quantize");
  }
  // Evenly spaced training rows (deterministic, spread over the whole map).
  const int n = std::min(projected.rows, options.pq_max_training_rows);
  cv::Mat train(n, output_dim_, CV_32F);
  for (int i = 0; i < n; ++i) {
    const int src = static_cast<int>(static_cast<int64_t>(i) * projected.rows / n);
    projected.row(src).copyTo(train.row(i));
  }
  pq_m_ = m;
  pq_k_ = std::min(options.pq_centroids, n);
  const int sub = output_dim_ / m;
  pq_centroids_.create(m * pq_k_, sub, CV_32F);
  const cv::Mat& book = pq_centroids_;
  // One sub-space per task; each has its own generator, so the result is independent of threads.
  cv::parallel_for_(cv::Range(0, m), [&](const cv::Range& range) {
    for (int q = range.start; q < range.end; ++q) {
      cv::Mat x = train.colRange(q * sub, (q + 1) * sub).clone();
      cv::Mat c = KMeans(x, pq_k_, options.pq_iterations, options.pq_seed * 1000003u + q);
      c.copyTo(book.rowRange(q * pq_k_, (q + 1) * pq_k_));
    }
  });
  return Status::Ok();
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
    if (options.pq_subquantizers > 0 && options.pca_dims % options.pq_subquantizers == 0) {
      ReorderByEigenvalueAllocation(pca.eigenvalues, options.pq_subquantizers, &c.basis_);
    }
    cv::Mat centered;
    cv::subtract(samples, cv::repeat(c.mean_, samples.rows, 1), centered);
    projected = centered * c.basis_.t();
  }
  if (options.pq_subquantizers > 0) {
    HELIMAP_RETURN_IF_ERROR(c.TrainProductQuantizer(projected, options));
    // Distance-correction terms over all training rows (Jegou et al. 2011, Sec. III-D).
    std::vector<float> residual;
    HELIMAP_ASSIGN_OR_RETURN(cv::Mat y, c.Project(samples, &residual));
    HELIMAP_ASSIGN_OR_RETURN(cv::Mat codes, c.Encode(samples));
    HELIMAP_ASSIGN_OR_RETURN(cv::Mat recon, c.Decode(codes));
    double residual_sum = 0;
    for (float r : residual) residual_sum += r;
    c.pq_mean_residual_sq_ = static_cast<float>(residual_sum / samples.rows);
    c.pq_mean_distortion_sq_ =
        static_cast<float>(cv::norm(y, recon, cv::NORM_L2SQR) / samples.rows);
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

Expected<cv::Mat> DescriptorCodec::Project(const cv::Mat& descriptors,
                                           std::vector<float>* residual_sq) const {
  if (descriptors.type() != CV_32F || descriptors.cols != input_dim_) {
    return Status::InvalidArgument("descriptor codec '" + encoding_ +
                                   "': expected float32 rows of " + std::to_string(input_dim_) +
                                   " values");
  }
  if (!pca_) {
    if (residual_sq != nullptr) residual_sq->assign(descriptors.rows, 0.0f);
    return cv::Mat(descriptors.clone());
  }
  cv::Mat centered;
  cv::subtract(descriptors, cv::repeat(mean_, descriptors.rows, 1), centered);
  cv::Mat y = centered * basis_.t();
  if (residual_sq != nullptr) {
    // The basis rows are orthonormal: |x - mean|^2 = |y|^2 + |dropped part|^2.
    residual_sq->resize(descriptors.rows);
    for (int r = 0; r < descriptors.rows; ++r) {
      const double full = cv::norm(centered.row(r), cv::NORM_L2SQR);
      const double kept = cv::norm(y.row(r), cv::NORM_L2SQR);
      (*residual_sq)[r] = static_cast<float>(std::max(0.0, full - kept));
    }
  }
  return y;
}

Expected<cv::Mat> DescriptorCodec::Encode(const cv::Mat& descriptors) const {
  HELIMAP_ASSIGN_OR_RETURN(cv::Mat y, Project(descriptors));
  if (pq_m_ > 0) {
    const int sub = output_dim_ / pq_m_;
    cv::Mat out(y.rows, pq_m_, CV_8U);
    for (int r = 0; r < y.rows; ++r) {
      const float* in = y.ptr<float>(r);
      uint8_t* o = out.ptr<uint8_t>(r);
      for (int q = 0; q < pq_m_; ++q) {
        int best = 0;
        float best_d = std::numeric_limits<float>::max();
        for (int k = 0; k < pq_k_; ++k) {
          const float d = SquaredDistance(in + q * sub, pq_centroid(q, k), sub);
          if (d < best_d) {
            best_d = d;
            best = k;
          }
        }
        o[q] = static_cast<uint8_t>(best);
      }
    }
    return out;
  }
  if (!quantize_) return y;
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

Expected<cv::Mat> DescriptorCodec::Decode(const cv::Mat& encoded) const {
  const int want_type = quantized() ? CV_8U : CV_32F;
  const int want_cols = pq_m_ > 0 ? pq_m_ : output_dim_;
  if (encoded.type() != want_type || encoded.cols != want_cols) {
    return Status::InvalidArgument("descriptor codec '" + encoding_ + "': expected " +
                                   (quantized() ? "uint8" : "float32") + " rows of " +
                                   std::to_string(want_cols) + " values to decode");
  }
  if (!quantized()) return cv::Mat(encoded.clone());
  cv::Mat out(encoded.rows, output_dim_, CV_32F);
  const int sub = pq_m_ > 0 ? output_dim_ / pq_m_ : 0;
  for (int r = 0; r < encoded.rows; ++r) {
    const uint8_t* in = encoded.ptr<uint8_t>(r);
    float* o = out.ptr<float>(r);
    if (pq_m_ == 0) {
      for (int d = 0; d < output_dim_; ++d) o[d] = step_ * in[d] + offset_.at<float>(d);
      continue;
    }
    for (int q = 0; q < pq_m_; ++q) {
      if (in[q] >= pq_k_) {
        return Status::InvalidArgument("descriptor codec '" + encoding_ + "': row " +
                                       std::to_string(r) + " has PQ code " + std::to_string(in[q]) +
                                       " >= " + std::to_string(pq_k_) + " centroids");
      }
      std::memcpy(o + q * sub, pq_centroid(q, in[q]), sizeof(float) * sub);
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
  if (!pca_ && !quantize_ && pq_m_ == 0) return b;
  b.resize(4);
  std::memcpy(b.data(), "HCB1", 4);
  PutU32(&b, static_cast<uint32_t>(input_dim_));
  PutU32(&b, static_cast<uint32_t>(output_dim_));
  PutU32(&b, (pca_ ? 1u : 0u) | (quantize_ ? 2u : 0u) | (pq_m_ > 0 ? 4u : 0u));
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
  if (pq_m_ > 0) {
    PutU32(&b, static_cast<uint32_t>(pq_m_));
    PutU32(&b, static_cast<uint32_t>(pq_k_));
    PutFloats(&b, pq_centroids_);
    for (float v : {pq_mean_residual_sq_, pq_mean_distortion_sq_}) {
      const size_t n = b.size();
      b.resize(n + 4);
      std::memcpy(b.data() + n, &v, 4);
    }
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
  const bool pq = o.pq_subquantizers > 0;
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
  if (flags != ((c.pca_ ? 1u : 0u) | (c.quantize_ ? 2u : 0u) | (pq ? 4u : 0u)) || in_dim == 0 ||
      in_dim > 65536 || out_dim == 0 || out_dim > in_dim || (!c.pca_ && out_dim != in_dim) ||
      (c.pca_ && out_dim != static_cast<uint32_t>(o.pca_dims))) {
    return Status::Corruption(what + ": dimensions or flags do not match the encoding");
  }
  uint32_t pq_m = 0, pq_k = 0;
  const uint64_t pq_at = 16 + (c.pca_ ? 4ull * in_dim * (1ull + out_dim) : 0) +
                         (c.quantize_ ? 4ull + 4ull * out_dim : 0);
  if (pq) {
    if (size < pq_at + 8 + 8) return Status::Corruption(what + ": truncated before the PQ header");
    std::memcpy(&pq_m, data + pq_at, 4);
    std::memcpy(&pq_k, data + pq_at + 4, 4);
    if (pq_m != static_cast<uint32_t>(o.pq_subquantizers) || out_dim % pq_m != 0 || pq_k < 1 ||
        pq_k > 256) {
      return Status::Corruption(what + ": PQ has " + std::to_string(pq_m) + " sub-quantizers of " +
                                std::to_string(pq_k) + " centroids for " + std::to_string(out_dim) +
                                " dimensions");
    }
  }
  const uint64_t expected = pq_at + (pq ? 8ull + 4ull * out_dim * pq_k + 8ull : 0) + 8;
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
    p += 4ull * out_dim;
  }
  if (pq) {
    p += 8;
    c.pq_m_ = static_cast<int>(pq_m);
    c.pq_k_ = static_cast<int>(pq_k);
    c.pq_centroids_.create(c.pq_m_ * c.pq_k_, c.output_dim_ / c.pq_m_, CV_32F);
    std::memcpy(c.pq_centroids_.ptr<float>(), p, 4ull * out_dim * pq_k);
    p += 4ull * out_dim * pq_k;
    if (!cv::checkRange(c.pq_centroids_)) {
      return Status::Corruption(what + ": PQ centroids are not finite");
    }
    std::memcpy(&c.pq_mean_residual_sq_, p, 4);
    std::memcpy(&c.pq_mean_distortion_sq_, p + 4, 4);
    if (!(c.pq_mean_residual_sq_ >= 0) || !(c.pq_mean_distortion_sq_ >= 0) ||
        !std::isfinite(c.pq_mean_residual_sq_) || !std::isfinite(c.pq_mean_distortion_sq_)) {
      return Status::Corruption(what + ": PQ distance corrections are negative or not finite");
    }
  }
  return c;
}

}  // namespace helimap::features
