// The adaptive detection threshold (min_features), the upsampling of small images
// (upsample_below_px) and their storage in the package's feature configuration (version 3, with
// version-2 configurations still read as "off").
#include <gtest/gtest.h>

#include <cstring>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "features/feature_config.h"
#include "features/feature_extractor.h"
#include "tests/features/test_images.h"

namespace helimap::features {
namespace {

using Options = FeatureExtractor::Options;

// The textured test image with its contrast squeezed to about a tenth around mid-grey, as a hazy
// or underexposed frame looks (equalization is switched off in the tests so that it stays so).
cv::Mat LowContrastImage(int width, int height, uint64_t seed) {
  cv::Mat image = testing::TexturedImage(width, height, seed, 200);
  cv::Mat out;
  image.convertTo(out, CV_8U, 0.1, 115.0);
  return out;
}

Options SurfOptionsOff() {
  Options o;
  o.type = FeatureType::kSurf;
  o.equalization = Equalization::kNone;
  o.surf.hessian_threshold = 1000.0;
  o.max_features = 0;
  return o;
}

bool SameFeatures(const ImageFeatures& a, const ImageFeatures& b) {
  if (a.keypoints.size() != b.keypoints.size()) return false;
  for (size_t i = 0; i < a.keypoints.size(); ++i) {
    if (std::memcmp(&a.keypoints[i], &b.keypoints[i], sizeof(cv::KeyPoint)) != 0) return false;
  }
  if (a.descriptors.size() != b.descriptors.size() ||
      a.descriptors.type() != b.descriptors.type()) {
    return false;
  }
  return a.descriptors.empty() || cv::norm(a.descriptors, b.descriptors, cv::NORM_INF) == 0.0;
}

ImageFeatures ExtractOrDie(const Options& o, const cv::Mat& image) {
  auto f = FeatureExtractor(o).Extract(image);
  EXPECT_TRUE(f.ok()) << f.status().ToString();
  return f.ok() ? *f : ImageFeatures{};
}

TEST(AdaptiveDetection, DefaultsAreOffAndPassCheckBadValuesNameTheField) {
  const Options o;
  EXPECT_TRUE(o.Check().ok());
  EXPECT_EQ(o.min_features, 0);
  EXPECT_EQ(o.upsample_below_px, 0);
  auto error_of = [](Options bad) { return bad.Check().ToString(); };
  Options b;
  b.min_features = -1;
  EXPECT_NE(error_of(b).find("min_features"), std::string::npos);
  b = Options();
  b.adaptive_threshold_factor = 1.0;
  EXPECT_NE(error_of(b).find("adaptive_threshold_factor"), std::string::npos);
  b = Options();
  b.adaptive_threshold_factor = 0.0;
  EXPECT_NE(error_of(b).find("adaptive_threshold_factor"), std::string::npos);
  b = Options();
  b.adaptive_min_threshold_ratio = 0.0;
  EXPECT_NE(error_of(b).find("adaptive_min_threshold_ratio"), std::string::npos);
  b = Options();
  b.adaptive_min_threshold_ratio = 1.5;
  EXPECT_NE(error_of(b).find("adaptive_min_threshold_ratio"), std::string::npos);
  b = Options();
  b.upsample_below_px = -3;
  EXPECT_NE(error_of(b).find("upsample_below_px"), std::string::npos);
}

TEST(AdaptiveDetection, LowContrastImageGetsAtLeastMinFeaturesAtALowerThreshold) {
  const cv::Mat image = LowContrastImage(320, 240, 11);
  Options off = SurfOptionsOff();
  const ImageFeatures plain = ExtractOrDie(off, image);
  EXPECT_EQ(plain.detection_passes, 1);
  EXPECT_EQ(plain.detection_threshold, 1000.0);
  const int wanted = 150;
  ASSERT_LT(static_cast<int>(plain.keypoints.size()), wanted / 2)
      << "the test image is not low-contrast enough to exercise the adaptive threshold";

  Options on = off;
  on.min_features = wanted;
  const ImageFeatures adaptive = ExtractOrDie(on, image);
  EXPECT_GE(static_cast<int>(adaptive.keypoints.size()), wanted);
  EXPECT_GT(adaptive.detection_passes, 1);
  EXPECT_LT(adaptive.detection_threshold, 1000.0);
  // Halving: the reported threshold is 1000 / 2^(passes - 1), and the pass before found too few.
  EXPECT_DOUBLE_EQ(adaptive.detection_threshold,
                   1000.0 / static_cast<double>(1 << (adaptive.detection_passes - 1)));
  Options previous = off;
  previous.surf.hessian_threshold = 2.0 * adaptive.detection_threshold;
  EXPECT_LT(static_cast<int>(ExtractOrDie(previous, image).keypoints.size()), wanted);

  // The result is exactly a single detection at the reported threshold.
  Options single = off;
  single.surf.hessian_threshold = adaptive.detection_threshold;
  EXPECT_TRUE(SameFeatures(adaptive, ExtractOrDie(single, image)));

  // max_features still caps the output after the adaptive passes.
  Options capped = on;
  capped.max_features = 100;
  const ImageFeatures capped_features = ExtractOrDie(capped, image);
  EXPECT_EQ(capped_features.keypoints.size(), 100u);
  EXPECT_EQ(capped_features.detection_threshold, adaptive.detection_threshold);
}

TEST(AdaptiveDetection, EnoughFeaturesAtTheConfiguredThresholdChangeNothing) {
  const cv::Mat image = testing::TexturedImage(320, 240, 5, 200);
  Options off = SurfOptionsOff();
  off.equalization = Equalization::kGlobalLuma;
  const ImageFeatures plain = ExtractOrDie(off, image);
  ASSERT_GT(plain.keypoints.size(), 50u);
  Options on = off;
  on.min_features = static_cast<int>(plain.keypoints.size());
  const ImageFeatures adaptive = ExtractOrDie(on, image);
  EXPECT_EQ(adaptive.detection_passes, 1);
  EXPECT_TRUE(SameFeatures(plain, adaptive));
}

TEST(AdaptiveDetection, StopsAtTheFloorWhenTheImageCannotGiveEnough) {
  cv::Mat flat(120, 160, CV_8UC1, cv::Scalar(128));
  cv::circle(flat, {80, 60}, 6, cv::Scalar(140), cv::FILLED);  // One weak blob.
  Options on = SurfOptionsOff();
  on.min_features = 1000;
  on.adaptive_threshold_factor = 0.5;
  on.adaptive_min_threshold_ratio = 0.05;  // 1000 -> 500 -> 250 -> 125 -> 62.5 -> 50 (floor).
  const ImageFeatures f = ExtractOrDie(on, flat);
  EXPECT_EQ(f.detection_passes, 6);
  EXPECT_DOUBLE_EQ(f.detection_threshold, 50.0);
  EXPECT_LT(f.keypoints.size(), 1000u);
}

TEST(AdaptiveDetection, OtherFamiliesLowerTheirOwnThreshold) {
  const cv::Mat image = LowContrastImage(320, 240, 23);
  struct Case {
    FeatureType type;
    double configured;
  };
  for (const Case& c : {Case{FeatureType::kSift, 0.04}, Case{FeatureType::kOrb, 20.0},
                        Case{FeatureType::kAkaze, 0.001}}) {
    SCOPED_TRACE(FeatureTypeName(c.type));
    Options off;
    off.type = c.type;
    off.equalization = Equalization::kNone;
    off.max_features = 0;
    const ImageFeatures plain = ExtractOrDie(off, image);
    EXPECT_EQ(plain.detection_threshold, c.configured);
    Options on = off;
    on.min_features = static_cast<int>(plain.keypoints.size()) + 50;
    const ImageFeatures adaptive = ExtractOrDie(on, image);
    EXPECT_GT(adaptive.detection_passes, 1);
    EXPECT_LT(adaptive.detection_threshold, c.configured);
    EXPECT_GT(adaptive.keypoints.size(), plain.keypoints.size());
    if (c.type == FeatureType::kOrb) {
      // FAST thresholds stay whole grey levels.
      EXPECT_EQ(adaptive.detection_threshold, static_cast<int>(adaptive.detection_threshold));
    }
  }
}

TEST(AdaptiveDetection, SameInputSameOutputAcrossRunsThreadsAndThePackageConfig) {
  const cv::Mat image = LowContrastImage(256, 192, 3);
  Options on = SurfOptionsOff();
  on.min_features = 200;
  on.upsample_below_px = 300;
  on.max_features = 180;
  on.selection = SpatialSelection::kGrid;
  on.surf.num_threads = 1;
  const ImageFeatures a = ExtractOrDie(on, image);
  ASSERT_GT(a.keypoints.size(), 0u);
  EXPECT_TRUE(SameFeatures(a, ExtractOrDie(on, image)));
  Options threads = on;
  threads.surf.num_threads = 2;
  EXPECT_TRUE(SameFeatures(a, ExtractOrDie(threads, image)));
  // What the rover does: rebuild the extractor from the stored configuration.
  auto rover = MakeExtractorFromConfig(ToFeatureConfig(on));
  ASSERT_TRUE(rover.ok()) << rover.status().ToString();
  auto b = rover->Extract(image);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_TRUE(SameFeatures(a, *b));
  EXPECT_EQ(a.detection_threshold, b->detection_threshold);
  EXPECT_EQ(a.detection_passes, b->detection_passes);
  EXPECT_EQ(b->detection_scale, 2.0);
}

// Gaussian blobs at known sub-pixel centres on a grey background.
cv::Mat BlobImage(int width, int height, const std::vector<cv::Point2f>& centres, double sigma) {
  cv::Mat image(height, width, CV_32F, cv::Scalar(60.0));
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      float v = 60.0f;
      for (const cv::Point2f& c : centres) {
        const double d2 = (x - c.x) * (x - c.x) + (y - c.y) * (y - c.y);
        v += static_cast<float>(150.0 * std::exp(-d2 / (2.0 * sigma * sigma)));
      }
      image.at<float>(y, x) = v;
    }
  }
  cv::Mat out;
  image.convertTo(out, CV_8U);
  return out;
}

TEST(AdaptiveDetection, UpsampledDetectionReturnsInputPixelCoordinates) {
  std::vector<cv::Point2f> centres;
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 3; ++j) centres.emplace_back(30.3f + 45.0f * i, 28.6f + 45.0f * j);
  }
  const cv::Mat image = BlobImage(200, 150, centres, 2.5);
  Options o = SurfOptionsOff();
  o.surf.hessian_threshold = 500.0;
  const ImageFeatures native = ExtractOrDie(o, image);
  Options up = o;
  up.upsample_below_px = 201;  // Longer side 200 < 201: enlarged.
  const ImageFeatures upsampled = ExtractOrDie(up, image);
  EXPECT_EQ(native.detection_scale, 1.0);
  EXPECT_EQ(upsampled.detection_scale, 2.0);
  // Each blob is found at its true centre, in input pixels, by both, with the same size (the
  // upsampled size is halved back).
  for (const ImageFeatures* f : {&native, &upsampled}) {
    for (const cv::Point2f& c : centres) {
      double best = 1e9;
      float size = 0.0f;
      for (const cv::KeyPoint& k : f->keypoints) {
        const double d = cv::norm(k.pt - c);
        if (d < best) {
          best = d;
          size = k.size;
        }
      }
      // Measured: 0.002 px native, 0.005 px upsampled; a half-pixel convention slip gives 0.25.
      EXPECT_LT(best, 0.05) << "blob at " << c << ", scale " << f->detection_scale;
      // A Gaussian blob of sigma 2.5 px is found at SURF size ~14.6 px (scale 1.2 * size / 9).
      EXPECT_NEAR(size, 14.6f, 1.0f) << "blob at " << c << ", scale " << f->detection_scale;
    }
  }
  // At or above the limit the image is not enlarged and the output is the plain one.
  Options at_limit = o;
  at_limit.upsample_below_px = 200;
  const ImageFeatures same = ExtractOrDie(at_limit, image);
  EXPECT_EQ(same.detection_scale, 1.0);
  EXPECT_TRUE(SameFeatures(native, same));
}

TEST(AdaptiveDetection, UpsamplingASmallTexturedImageFindsMorePoints) {
  const cv::Mat image = testing::TexturedImage(256, 192, 9, 300);
  Options o = SurfOptionsOff();
  o.equalization = Equalization::kGlobalLuma;
  o.surf.hessian_threshold = 200.0;
  const size_t native = ExtractOrDie(o, image).keypoints.size();
  o.upsample_below_px = 400;
  const ImageFeatures up = ExtractOrDie(o, image);
  EXPECT_GT(up.keypoints.size(), native + native / 4);
  for (const cv::KeyPoint& k : up.keypoints) {
    EXPECT_GE(k.pt.x, -0.5f);
    EXPECT_GE(k.pt.y, -0.5f);
    EXPECT_LE(k.pt.x, 255.5f);
    EXPECT_LE(k.pt.y, 191.5f);
  }
}

// ---- configuration ----

TEST(AdaptiveDetectionConfig, NewKeysRoundTripInVersion3) {
  Options o;
  o.min_features = 777;
  o.adaptive_threshold_factor = 0.7;
  o.adaptive_min_threshold_ratio = 0.1 / 3.0;
  o.upsample_below_px = 640;
  const featuredb::FeatureConfig config = ToFeatureConfig(o);
  EXPECT_EQ(*config.FindParameter("config_version"), "3");
  EXPECT_EQ(*config.FindParameter("min_features"), "777");
  auto back = FromFeatureConfig(config);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->min_features, 777);
  EXPECT_EQ(back->adaptive_threshold_factor, 0.7);
  EXPECT_EQ(back->adaptive_min_threshold_ratio, 0.1 / 3.0);
  EXPECT_EQ(back->upsample_below_px, 640);
  EXPECT_EQ(ToFeatureConfig(*back), config);
}

// A configuration as a version-2 build wrote it: no version-3 keys.
featuredb::FeatureConfig Version2Config(const Options& o) {
  featuredb::FeatureConfig c = ToFeatureConfig(o);
  std::vector<std::pair<std::string, std::string>> kept;
  for (const auto& kv : c.parameters) {
    if (kv.first == "min_features" || kv.first == "adaptive_threshold_factor" ||
        kv.first == "adaptive_min_threshold_ratio" || kv.first == "upsample_below_px") {
      continue;
    }
    kept.push_back(kv);
  }
  c.parameters = kept;
  c.SetParameter("config_version", "2");
  return c;
}

TEST(AdaptiveDetectionConfig, Version2MapsStillLoadWithTheOptionsOff) {
  Options o;
  o.surf.hessian_threshold = 1000.0;
  o.max_features = 6000;
  o.selection = SpatialSelection::kGrid;
  const featuredb::FeatureConfig v2 = Version2Config(o);
  auto back = FromFeatureConfig(v2);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->min_features, 0);
  EXPECT_EQ(back->upsample_below_px, 0);
  EXPECT_EQ(back->surf.hessian_threshold, 1000.0);
  EXPECT_EQ(back->max_features, 6000);
  // It computes what the version-2 build computed: the same as these options with everything off.
  const cv::Mat image = testing::TexturedImage(256, 192, 4, 200);
  auto rover = MakeExtractorFromConfig(v2);
  ASSERT_TRUE(rover.ok());
  auto a = rover->Extract(image);
  ASSERT_TRUE(a.ok());
  EXPECT_TRUE(SameFeatures(*a, ExtractOrDie(o, image)));
}

TEST(AdaptiveDetectionConfig, VersionMismatchesAreErrorsNamingTheKey) {
  Options o;
  // A version-3 key in a version-2 configuration.
  featuredb::FeatureConfig c = Version2Config(o);
  c.parameters.emplace_back("min_features", "100");
  auto r = FromFeatureConfig(c);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("min_features"), std::string::npos);
  EXPECT_NE(r.status().message().find("version 2"), std::string::npos) << r.status().ToString();
  // A version-3 configuration must carry its keys.
  c = ToFeatureConfig(o);
  std::vector<std::pair<std::string, std::string>> kept;
  for (const auto& kv : c.parameters) {
    if (kv.first != "upsample_below_px") kept.push_back(kv);
  }
  c.parameters = kept;
  r = FromFeatureConfig(c);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("upsample_below_px"), std::string::npos);
  // Out-of-range values are rejected by name.
  c = ToFeatureConfig(o);
  c.SetParameter("adaptive_threshold_factor", "1.5");
  r = FromFeatureConfig(c);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("adaptive_threshold_factor"), std::string::npos);
  // Version 1 (another descriptor layout) and unknown versions stay unsupported.
  for (const char* v : {"1", "4", "x"}) {
    c = ToFeatureConfig(o);
    c.SetParameter("config_version", v);
    r = FromFeatureConfig(c);
    ASSERT_FALSE(r.ok()) << v;
    EXPECT_EQ(r.status().code(), StatusCode::kUnsupported) << v;
    EXPECT_NE(r.status().message().find("rebuild the map"), std::string::npos);
  }
}

}  // namespace
}  // namespace helimap::features
