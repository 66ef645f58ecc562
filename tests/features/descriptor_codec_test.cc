// The descriptor codec: option checks, encoding names, product quantization (training determinism,
// reconstruction error, eigenvalue allocation, codebook round trip) and corrupt codebooks.
#include "features/descriptor_codec.h"

#include <gtest/gtest.h>

#include <cstring>
#include <limits>
#include <vector>

#include "base/checksum.h"

namespace helimap::features {
namespace {

// SURF-like 64-d rows: 40 clusters, per-dimension scales decaying so that PCA has a spectrum.
cv::Mat Samples(int rows, int dim, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat centres(40, dim, CV_32F);
  rng.fill(centres, cv::RNG::NORMAL, 0.0, 1.0);
  cv::Mat out(rows, dim, CV_32F);
  for (int r = 0; r < rows; ++r) {
    const int c = rng.uniform(0, 40);
    for (int d = 0; d < dim; ++d) {
      const float scale = 1.0f / (1.0f + 0.15f * d);
      out.at<float>(r, d) =
          scale * (centres.at<float>(c, d) + static_cast<float>(rng.gaussian(0.3)));
    }
  }
  return out;
}

double MeanSquaredError(const cv::Mat& a, const cv::Mat& b) {
  return cv::norm(a, b, cv::NORM_L2SQR) / a.rows;
}

// Overwrites `bytes` at `offset` and reseals the trailing checksum, so that only the semantic
// checks can catch the change.
std::vector<uint8_t> Resealed(std::vector<uint8_t> book, size_t offset, const void* bytes,
                              size_t n) {
  std::memcpy(book.data() + offset, bytes, n);
  const uint64_t h = Xxh3_64(book.data(), book.size() - 8);
  std::memcpy(book.data() + book.size() - 8, &h, 8);
  return book;
}

TEST(DescriptorCodec, DefaultsPassCheckAndBadFieldsAreNamed) {
  EXPECT_TRUE(CodecOptions().Check().ok());
  CodecOptions o;
  o.pq_subquantizers = 8;
  o.quantize_u8 = true;
  EXPECT_NE(o.Check().message().find("quantize_u8"), std::string::npos);
  o.quantize_u8 = false;
  o.pq_centroids = 257;
  EXPECT_NE(o.Check().message().find("pq_centroids"), std::string::npos);
  o.pq_centroids = 1;
  EXPECT_FALSE(o.Check().ok());
  o.pq_centroids = 256;
  o.pq_iterations = 0;
  EXPECT_NE(o.Check().message().find("pq_iterations"), std::string::npos);
  o.pq_iterations = 5;
  o.pq_max_training_rows = 1;
  EXPECT_NE(o.Check().message().find("pq_max_training_rows"), std::string::npos);
  o.pq_max_training_rows = 100;
  o.pq_subquantizers = -1;
  EXPECT_NE(o.Check().message().find("pq_subquantizers"), std::string::npos);
}

TEST(DescriptorCodec, ParsesProductQuantizationNames) {
  auto pq = ParseCompression("pq16");
  ASSERT_TRUE(pq.ok());
  EXPECT_EQ(pq->pq_subquantizers, 16);
  EXPECT_FALSE(pq->pca);
  EXPECT_EQ(pq->EncodingName(), "pq16");
  EXPECT_FALSE(pq->is_raw());
  auto pca_pq = ParseCompression("pca32-pq8");
  ASSERT_TRUE(pca_pq.ok());
  EXPECT_TRUE(pca_pq->pca);
  EXPECT_EQ(pca_pq->pca_dims, 32);
  EXPECT_EQ(pca_pq->EncodingName(), "pca32_pq8");
  EXPECT_EQ(ParseCompression("pca32_pq8")->EncodingName(), "pca32_pq8");
  EXPECT_EQ(ParseCompression("pca24-u8")->EncodingName(), "pca24_u8");
  for (const char* bad : {"pq0", "pq", "pqx", "pca32-pq8-u8", "pca32-u8-pq8", "pq8-pca32"}) {
    EXPECT_FALSE(ParseCompression(bad).ok()) << bad;
  }
}

TEST(DescriptorCodec, ProductQuantizerTrainsDeterministicallyAndRoundTrips) {
  const cv::Mat samples = Samples(1500, 64, 1);
  for (const char* name : {"pq8", "pca32_pq8"}) {
    CodecOptions o = *ParseCompression(name);
    o.pq_centroids = 64;
    auto a = DescriptorCodec::Train(samples, o);
    auto b = DescriptorCodec::Train(samples, o);
    ASSERT_TRUE(a.ok() && b.ok()) << a.status().ToString();
    EXPECT_TRUE(a->product_quantized());
    EXPECT_EQ(a->pq_subquantizers(), 8);
    EXPECT_EQ(a->pq_centroids(), 64);
    EXPECT_EQ(a->EncodedRowBytes(), 8u);
    const std::vector<uint8_t> book = a->SerializeCodebook();
    EXPECT_EQ(book, b->SerializeCodebook()) << name;
    // 16 header + (PCA mean + basis) + 8 PQ header + M*K*sub floats + 2 corrections + checksum.
    const size_t out_dim = std::string(name) == "pq8" ? 64 : 32;
    const size_t pca_bytes = out_dim == 64 ? 0 : 4 * 64 * (1 + 32);
    EXPECT_EQ(book.size(), 16 + pca_bytes + 8 + 4 * out_dim * 64 + 8 + 8);
    auto loaded = DescriptorCodec::Load(name, book.data(), book.size());
    ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
    EXPECT_EQ(loaded->SerializeCodebook(), book);
    auto ea = a->Encode(samples);
    auto eb = loaded->Encode(samples);
    ASSERT_TRUE(ea.ok() && eb.ok());
    EXPECT_EQ(ea->type(), CV_8U);
    EXPECT_EQ(ea->cols, 8);
    EXPECT_EQ(cv::norm(*ea, *eb, cv::NORM_INF), 0.0);
    // The other seed gives another codebook (the seed is used).
    o.pq_seed = 7;
    EXPECT_NE(DescriptorCodec::Train(samples, o)->SerializeCodebook(), book);
  }
}

TEST(DescriptorCodec, MoreSubQuantizersReconstructBetter) {
  // Train and test rows from the same clusters.
  const cv::Mat all = Samples(3000, 64, 2);
  const cv::Mat train = all.rowRange(0, 2000), test = all.rowRange(2000, 3000);
  double total_variance = 0;
  {
    cv::Mat mean;
    cv::reduce(test, mean, 0, cv::REDUCE_AVG);
    total_variance = MeanSquaredError(test, cv::repeat(mean, test.rows, 1));
  }
  double previous = std::numeric_limits<double>::infinity();
  for (const char* name : {"pq4", "pq8", "pq16", "pq32"}) {
    auto codec = DescriptorCodec::Train(train, *ParseCompression(name));
    ASSERT_TRUE(codec.ok());
    auto codes = codec->Encode(test);
    ASSERT_TRUE(codes.ok());
    auto decoded = codec->Decode(*codes);
    ASSERT_TRUE(decoded.ok());
    const double mse = MeanSquaredError(test, *decoded);
    EXPECT_LT(mse, previous) << name;
    EXPECT_LT(mse, 0.5 * total_variance) << name;
    previous = mse;
  }
  // 32 sub-quantizers of 2 dimensions leave little error.
  EXPECT_LT(previous, 0.1 * total_variance);
}

TEST(DescriptorCodec, EigenvalueAllocationBalancesSubspaceVariance) {
  const cv::Mat samples = Samples(3000, 64, 4);
  auto pca_pq = DescriptorCodec::Train(samples, *ParseCompression("pca16_pq4"));
  auto pca_only = DescriptorCodec::Train(samples, *ParseCompression("pca16"));
  ASSERT_TRUE(pca_pq.ok() && pca_only.ok());
  auto spread = [&](const DescriptorCodec& c) {
    const cv::Mat y = *c.Project(samples);
    std::vector<double> v(4, 0.0);
    for (int d = 0; d < 16; ++d) {
      cv::Scalar mean, sd;
      cv::meanStdDev(y.col(d), mean, sd);
      v[d / 4] += sd[0] * sd[0];
    }
    return *std::max_element(v.begin(), v.end()) / *std::min_element(v.begin(), v.end());
  };
  // PCA order puts the largest axes in sub-space 0; the allocation spreads them.
  EXPECT_GT(spread(*pca_only), 3.0);
  EXPECT_LT(spread(*pca_pq), 1.6);
  // Same sub-space (the axes are only permuted): total projected variance is unchanged.
  EXPECT_NEAR(cv::norm(*pca_pq->Project(samples)), cv::norm(*pca_only->Project(samples)),
              1e-3 * cv::norm(*pca_only->Project(samples)));
}

TEST(DescriptorCodec, FewTrainingRowsGiveFewerCentroids) {
  const cv::Mat samples = Samples(50, 64, 5);
  auto codec = DescriptorCodec::Train(samples, *ParseCompression("pq8"));
  ASSERT_TRUE(codec.ok()) << codec.status().ToString();
  EXPECT_EQ(codec->pq_centroids(), 50);
  // Every training row is its own centroid in every sub-space: exact reconstruction.
  auto decoded = codec->Decode(*codec->Encode(samples));
  ASSERT_TRUE(decoded.ok());
  EXPECT_LT(cv::norm(samples, *decoded, cv::NORM_INF), 1e-5);
  // A code >= K is rejected, not read past the centroids.
  cv::Mat bad = *codec->Encode(samples.rowRange(0, 1));
  bad.at<uint8_t>(0, 3) = 50;
  EXPECT_EQ(codec->Decode(bad).status().code(), StatusCode::kInvalidArgument);
}

TEST(DescriptorCodec, RejectsSubQuantizersThatDoNotDivideTheDimension) {
  const cv::Mat samples = Samples(500, 64, 6);
  auto codec = DescriptorCodec::Train(samples, *ParseCompression("pq7"));
  EXPECT_EQ(codec.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(codec.status().message().find("divide"), std::string::npos);
  EXPECT_FALSE(DescriptorCodec::Train(samples, *ParseCompression("pca30-pq8")).ok());
  // Wrong input width when encoding.
  auto ok = DescriptorCodec::Train(samples, *ParseCompression("pq8"));
  ASSERT_TRUE(ok.ok());
  EXPECT_FALSE(ok->Encode(cv::Mat::zeros(2, 32, CV_32F)).ok());
  EXPECT_FALSE(ok->Decode(cv::Mat::zeros(2, 4, CV_8U)).ok());
}

TEST(DescriptorCodec, CorruptProductQuantizerCodebooksAreRejected) {
  const cv::Mat samples = Samples(600, 64, 7);
  CodecOptions o = *ParseCompression("pca16_pq4");
  o.pq_centroids = 32;
  auto codec = DescriptorCodec::Train(samples, o);
  ASSERT_TRUE(codec.ok());
  const std::vector<uint8_t> book = codec->SerializeCodebook();
  ASSERT_TRUE(DescriptorCodec::Load("pca16_pq4", book.data(), book.size()).ok());
  // Any flipped byte fails the checksum; every truncation fails too.
  for (size_t i = 0; i < book.size(); i += 7) {
    std::vector<uint8_t> bad = book;
    bad[i] ^= 0x20;
    EXPECT_EQ(DescriptorCodec::Load("pca16_pq4", bad.data(), bad.size()).status().code(),
              StatusCode::kCorruption)
        << "byte " << i;
  }
  for (size_t n : {size_t{0}, size_t{10}, size_t{30}, book.size() / 2, book.size() - 1}) {
    EXPECT_EQ(DescriptorCodec::Load("pca16_pq4", book.data(), n).status().code(),
              StatusCode::kCorruption)
        << n;
  }
  // The name must agree with the codebook.
  EXPECT_FALSE(DescriptorCodec::Load("pca16_pq8", book.data(), book.size()).ok());
  EXPECT_FALSE(DescriptorCodec::Load("pca16_u8", book.data(), book.size()).ok());
  // Resealed semantic damage: M, K and a centroid value.
  const size_t pq_at = 16 + 4 * 64 * (1 + 16);
  const uint32_t m8 = 8, k0 = 0, k300 = 300;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (const auto& bad :
       {Resealed(book, pq_at, &m8, 4), Resealed(book, pq_at + 4, &k0, 4),
        Resealed(book, pq_at + 4, &k300, 4), Resealed(book, pq_at + 8, &nan, 4)}) {
    auto s = DescriptorCodec::Load("pca16_pq4", bad.data(), bad.size()).status();
    EXPECT_EQ(s.code(), StatusCode::kCorruption) << s.ToString();
  }
}

}  // namespace
}  // namespace helimap::features
