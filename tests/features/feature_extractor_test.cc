#include "features/feature_extractor.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <thread>
#include <vector>

#include "tests/features/test_images.h"

namespace helimap::features {
namespace {

using Options = FeatureExtractor::Options;

Options OptionsFor(FeatureType type) {
  Options o;
  o.type = type;
  o.max_features = 500;
  o.surf.hessian_threshold = 400.0;
  return o;
}

// True when both feature sets are byte-identical (every keypoint field and descriptor byte).
bool SameBytes(const ImageFeatures& a, const ImageFeatures& b) {
  if (a.keypoints.size() != b.keypoints.size()) return false;
  for (size_t i = 0; i < a.keypoints.size(); ++i) {
    const cv::KeyPoint& x = a.keypoints[i];
    const cv::KeyPoint& y = b.keypoints[i];
    if (std::memcmp(&x.pt, &y.pt, sizeof(x.pt)) != 0 || x.size != y.size || x.angle != y.angle ||
        x.response != y.response || x.octave != y.octave || x.class_id != y.class_id) {
      return false;
    }
  }
  if (a.descriptors.size() != b.descriptors.size() || a.descriptors.type() != b.descriptors.type())
    return false;
  const size_t row_bytes = a.descriptors.cols * a.descriptors.elemSize();
  for (int r = 0; r < a.descriptors.rows; ++r) {
    if (std::memcmp(a.descriptors.ptr(r), b.descriptors.ptr(r), row_bytes) != 0) return false;
  }
  return true;
}

TEST(FeatureExtractor, DefaultOptionsPassCheck) { EXPECT_TRUE(Options().Check().ok()); }

TEST(FeatureExtractor, CheckNamesTheBadField) {
  Options o;
  o.max_features = -1;
  EXPECT_NE(o.Check().message().find("max_features"), std::string::npos);
  o = Options();
  o.sift.sigma = 0;
  EXPECT_NE(o.Check().message().find("sift.sigma"), std::string::npos);
  o = Options();
  o.orb.scale_factor = 1.0;
  EXPECT_NE(o.Check().message().find("orb.scale_factor"), std::string::npos);
  o = Options();
  o.akaze.descriptor_size = 1000;
  EXPECT_NE(o.Check().message().find("akaze.descriptor_size"), std::string::npos);
  o = Options();
  o.surf.num_octaves = 0;
  EXPECT_NE(o.Check().message().find("surf"), std::string::npos);
  o = Options();
  o.selection = SpatialSelection::kGrid;
  o.max_features = 0;
  EXPECT_NE(o.Check().message().find("selection"), std::string::npos);
  o = Options();
  o.anms_robustness = 1.5;
  EXPECT_NE(o.Check().message().find("anms_robustness"), std::string::npos);
  o = Options();
  o.clahe.clip_limit = -1;
  EXPECT_NE(o.Check().message().find("clip_limit"), std::string::npos);
}

TEST(FeatureExtractor, EveryTypeProducesSortedFeaturesOfTheAnnouncedShape) {
  const cv::Mat image = testing::TexturedImage(320, 240, 11);
  for (FeatureType type : {FeatureType::kSurf, FeatureType::kSift, FeatureType::kRootSift,
                           FeatureType::kOrb, FeatureType::kAkaze}) {
    SCOPED_TRACE(FeatureTypeName(type));
    FeatureExtractor extractor(OptionsFor(type));
    auto features = extractor.Extract(image);
    ASSERT_TRUE(features.ok()) << features.status().ToString();
    EXPECT_GT(features->keypoints.size(), 30u);
    EXPECT_LE(features->keypoints.size(), 500u);
    const DescriptorInfo info = extractor.descriptor_info();
    EXPECT_EQ(features->info.type, info.type);
    EXPECT_EQ(features->descriptors.rows, static_cast<int>(features->keypoints.size()));
    EXPECT_EQ(features->descriptors.cols, info.mat_cols);
    EXPECT_EQ(features->descriptors.type(), DescriptorMatType(info.type));
    EXPECT_EQ(info.dim % (info.type == DescriptorType::kBinary ? 8 : 1), 0);
    for (size_t i = 1; i < features->keypoints.size(); ++i) {
      EXPECT_GE(features->keypoints[i - 1].response, features->keypoints[i].response);
    }
    for (const cv::KeyPoint& k : features->keypoints) {
      EXPECT_GE(k.pt.x, -1.0f);
      EXPECT_LE(k.pt.x, 320.0f);
      EXPECT_GE(k.pt.y, -1.0f);
      EXPECT_LE(k.pt.y, 240.0f);
    }
  }
}

TEST(FeatureExtractor, DescriptorShapes) {
  EXPECT_EQ(DescriptorInfoFor(OptionsFor(FeatureType::kSurf)).dim, 64);
  Options o = OptionsFor(FeatureType::kSurf);
  o.surf.extended = true;
  EXPECT_EQ(DescriptorInfoFor(o).dim, 128);
  o = OptionsFor(FeatureType::kSift);
  o.sift.uint8_descriptors = true;
  EXPECT_EQ(DescriptorInfoFor(o).type, DescriptorType::kUint8);
  EXPECT_EQ(DescriptorInfoFor(o).bytes_per_row, 128);
  const DescriptorInfo orb = DescriptorInfoFor(OptionsFor(FeatureType::kOrb));
  EXPECT_EQ(orb.dim, 256);
  EXPECT_EQ(orb.mat_cols, 32);
  const DescriptorInfo akaze = DescriptorInfoFor(OptionsFor(FeatureType::kAkaze));
  EXPECT_EQ(akaze.mat_cols, 61);  // 486 bits padded to 61 bytes.
  EXPECT_EQ(akaze.dim, 488);
}

TEST(FeatureExtractor, RootSiftIsUnitNormAndNonNegative) {
  FeatureExtractor extractor(OptionsFor(FeatureType::kRootSift));
  auto features = extractor.Extract(testing::TexturedImage(320, 240, 12));
  ASSERT_TRUE(features.ok());
  ASSERT_GT(features->descriptors.rows, 0);
  for (int r = 0; r < features->descriptors.rows; ++r) {
    const cv::Mat row = features->descriptors.row(r);
    EXPECT_NEAR(cv::norm(row, cv::NORM_L2), 1.0, 1e-4);
    double lo = 0;
    cv::minMaxLoc(row, &lo);
    EXPECT_GE(lo, 0.0);
  }
}

TEST(FeatureExtractor, SiftUint8IsTheRoundedFloatDescriptor) {
  Options f = OptionsFor(FeatureType::kSift);
  Options u = f;
  u.sift.uint8_descriptors = true;
  const cv::Mat image = testing::TexturedImage(320, 240, 13);
  auto ff = FeatureExtractor(f).Extract(image);
  auto uu = FeatureExtractor(u).Extract(image);
  ASSERT_TRUE(ff.ok() && uu.ok());
  ASSERT_EQ(uu->descriptors.type(), CV_8U);
  ASSERT_EQ(ff->keypoints.size(), uu->keypoints.size());
  cv::Mat rounded;
  ff->descriptors.convertTo(rounded, CV_8U);
  // Ties in the sort may order equal-response keypoints differently only if descriptors differ;
  // compare the whole matrix.
  EXPECT_LE(cv::norm(rounded, uu->descriptors, cv::NORM_INF), 1.0);
}

TEST(FeatureExtractor, SameImageAndOptionsGiveIdenticalBytesAcrossRunsAndThreads) {
  const cv::Mat image = testing::TexturedImage(320, 240, 21);
  for (FeatureType type :
       {FeatureType::kSurf, FeatureType::kSift, FeatureType::kOrb, FeatureType::kAkaze}) {
    SCOPED_TRACE(FeatureTypeName(type));
    Options o = OptionsFor(type);
    o.selection = SpatialSelection::kAnms;
    const FeatureExtractor extractor(o);
    auto reference = extractor.Extract(image);
    ASSERT_TRUE(reference.ok()) << reference.status().ToString();
    auto again = extractor.Extract(image);
    ASSERT_TRUE(again.ok());
    EXPECT_TRUE(SameBytes(*reference, *again));

    // Concurrent calls on one extractor.
    std::vector<ImageFeatures> results(3);
    std::vector<std::thread> threads;
    for (size_t t = 0; t < results.size(); ++t) {
      threads.emplace_back([&, t] {
        auto f = extractor.Extract(image);
        if (f.ok()) results[t] = std::move(*f);
      });
    }
    for (std::thread& t : threads) t.join();
    for (const ImageFeatures& f : results) EXPECT_TRUE(SameBytes(*reference, f));

    // OpenCV's own thread pool restricted to one thread.
    const int threads_before = cv::getNumThreads();
    cv::setNumThreads(1);
    auto single = extractor.Extract(image);
    cv::setNumThreads(threads_before);
    ASSERT_TRUE(single.ok());
    EXPECT_TRUE(SameBytes(*reference, *single));
  }
}

TEST(FeatureExtractor, MaxFeaturesKeepsTheStrongest) {
  const cv::Mat image = testing::TexturedImage(320, 240, 31);
  Options all = OptionsFor(FeatureType::kSift);
  all.max_features = 0;
  auto everything = FeatureExtractor(all).Extract(image);
  ASSERT_TRUE(everything.ok());
  ASSERT_GT(everything->keypoints.size(), 100u);
  Options some = all;
  some.max_features = 50;
  auto strongest = FeatureExtractor(some).Extract(image);
  ASSERT_TRUE(strongest.ok());
  ASSERT_EQ(strongest->keypoints.size(), 50u);
  for (size_t i = 0; i < 50; ++i) {
    EXPECT_EQ(strongest->keypoints[i].pt, everything->keypoints[i].pt);
    EXPECT_EQ(cv::norm(strongest->descriptors.row(static_cast<int>(i)),
                       everything->descriptors.row(static_cast<int>(i)), cv::NORM_INF),
              0.0);
  }
}

TEST(FeatureExtractor, AcceptsSixteenBitGreyAndColour) {
  cv::Mat colour16;
  testing::TexturedImage(320, 240, 41).convertTo(colour16, CV_16UC3, 257.0);
  cv::Mat gray16;
  cv::cvtColor(colour16, gray16, cv::COLOR_BGR2GRAY);
  const FeatureExtractor extractor(OptionsFor(FeatureType::kSift));
  for (const cv::Mat& image : {colour16, gray16}) {
    auto features = extractor.Extract(image);
    ASSERT_TRUE(features.ok()) << features.status().ToString();
    EXPECT_GT(features->keypoints.size(), 30u);
  }
  EXPECT_EQ(extractor.Extract(cv::Mat()).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(extractor.Extract(cv::Mat(10, 10, CV_32FC1, cv::Scalar(0))).status().code(),
            StatusCode::kInvalidArgument);
}

TEST(FeatureExtractor, FlatImageGivesNoFeaturesButTheRightShape) {
  const cv::Mat flat(64, 64, CV_8UC1, cv::Scalar(128));
  for (FeatureType type :
       {FeatureType::kSift, FeatureType::kOrb, FeatureType::kAkaze, FeatureType::kSurf}) {
    FeatureExtractor extractor(OptionsFor(type));
    auto features = extractor.Extract(flat);
    ASSERT_TRUE(features.ok()) << FeatureTypeName(type) << ": " << features.status().ToString();
    EXPECT_TRUE(features->keypoints.empty());
    EXPECT_EQ(features->descriptors.rows, 0);
    EXPECT_EQ(features->descriptors.cols, extractor.descriptor_info().mat_cols);
  }
}

// Points of a dense strong cluster in the left quarter and sparse weak points on the right.
ImageFeatures ClusteredFeatures() {
  ImageFeatures f;
  cv::RNG rng(7);
  for (int i = 0; i < 400; ++i) {
    f.keypoints.emplace_back(cv::Point2f(rng.uniform(0.f, 100.f), rng.uniform(0.f, 400.f)), 4.f,
                             -1.f, rng.uniform(50.f, 100.f));
  }
  for (int i = 0; i < 40; ++i) {
    f.keypoints.emplace_back(cv::Point2f(rng.uniform(200.f, 400.f), rng.uniform(0.f, 400.f)), 4.f,
                             -1.f, rng.uniform(1.f, 10.f));
  }
  f.descriptors = cv::Mat(static_cast<int>(f.keypoints.size()), 4, CV_32F);
  for (int r = 0; r < f.descriptors.rows; ++r) f.descriptors.row(r).setTo(r);
  return f;
}

int CountRight(const ImageFeatures& f) {
  int n = 0;
  for (const cv::KeyPoint& k : f.keypoints) n += k.pt.x >= 200.f ? 1 : 0;
  return n;
}

TEST(FeatureExtractor, GridAndAnmsKeepPointsInFeaturePoorAreas) {
  const cv::Size size(400, 400);
  ImageFeatures plain = ClusteredFeatures();
  ASSERT_TRUE(SortAndSelectFeatures(size, 100, SpatialSelection::kNone, 4, 4, 0.9, &plain).ok());
  EXPECT_EQ(plain.keypoints.size(), 100u);
  EXPECT_EQ(CountRight(plain), 0);

  ImageFeatures grid = ClusteredFeatures();
  ASSERT_TRUE(SortAndSelectFeatures(size, 100, SpatialSelection::kGrid, 4, 4, 0.9, &grid).ok());
  EXPECT_EQ(grid.keypoints.size(), 100u);
  // 8 of the 16 cells lie right of x = 200, with a quota of 6 each; there are only 40 points.
  EXPECT_GE(CountRight(grid), 30);

  ImageFeatures anms = ClusteredFeatures();
  ASSERT_TRUE(SortAndSelectFeatures(size, 100, SpatialSelection::kAnms, 4, 4, 0.9, &anms).ok());
  EXPECT_EQ(anms.keypoints.size(), 100u);
  // ANMS trades strength for spread less evenly than the grid (checked exactly against the
  // definition below) but still keeps a good part of the isolated weak points.
  EXPECT_GE(CountRight(anms), 12);

  // Descriptor rows follow their keypoints (row r was filled with value r, response order kept).
  for (const ImageFeatures* f : {&plain, &grid, &anms}) {
    const ImageFeatures original = ClusteredFeatures();
    for (size_t i = 0; i < f->keypoints.size(); ++i) {
      const int row = static_cast<int>(f->descriptors.at<float>(static_cast<int>(i), 0));
      EXPECT_EQ(original.keypoints[static_cast<size_t>(row)].pt, f->keypoints[i].pt);
      if (i > 0) {
        EXPECT_GE(f->keypoints[i - 1].response, f->keypoints[i].response);
      }
    }
  }
}

// Brute-force ANMS on `f` (any order) keeping `keep`, compared with SortAndSelectFeatures.
void ExpectAnmsLikeQuadraticDefinition(const cv::Size& size, ImageFeatures f, int keep) {
  ImageFeatures reference = f;
  ASSERT_TRUE(SortAndSelectFeatures(size, 0, SpatialSelection::kNone, 1, 1, 0.9, &reference).ok());
  // Brute force radii on the response-sorted list.
  const auto& k = reference.keypoints;
  std::vector<std::pair<double, int>> radii;
  for (size_t i = 0; i < k.size(); ++i) {
    double best = std::numeric_limits<double>::infinity();
    for (size_t j = 0; j < k.size(); ++j) {
      if (k[i].response < 0.9 * k[j].response) {
        const double dx = k[i].pt.x - k[j].pt.x;
        const double dy = k[i].pt.y - k[j].pt.y;
        best = std::min(best, dx * dx + dy * dy);
      }
    }
    radii.emplace_back(-best, static_cast<int>(i));
  }
  std::sort(radii.begin(), radii.end());
  std::vector<cv::Point2f> expected;
  for (int n = 0; n < keep; ++n) expected.push_back(k[static_cast<size_t>(radii[n].second)].pt);
  ASSERT_TRUE(SortAndSelectFeatures(size, keep, SpatialSelection::kAnms, 1, 1, 0.9, &f).ok());
  ASSERT_EQ(f.keypoints.size(), static_cast<size_t>(keep));
  std::vector<cv::Point2f> got;
  for (const cv::KeyPoint& kp : f.keypoints) got.push_back(kp.pt);
  auto less = [](const cv::Point2f& a, const cv::Point2f& b) {
    return a.x != b.x ? a.x < b.x : a.y < b.y;
  };
  std::sort(expected.begin(), expected.end(), less);
  std::sort(got.begin(), got.end(), less);
  EXPECT_EQ(got, expected);
}

TEST(FeatureExtractor, AnmsMatchesTheQuadraticDefinition) {
  ImageFeatures f;
  cv::RNG rng(99);
  for (int i = 0; i < 300; ++i) {
    f.keypoints.emplace_back(cv::Point2f(rng.uniform(0.f, 300.f), rng.uniform(0.f, 200.f)), 3.f,
                             -1.f, rng.uniform(1.f, 1000.f));
  }
  ExpectAnmsLikeQuadraticDefinition({300, 200}, f, 60);
  ExpectAnmsLikeQuadraticDefinition({400, 400}, ClusteredFeatures(), 100);
}

TEST(FeatureExtractor, SortingIsIndependentOfInputOrder) {
  ImageFeatures a = ClusteredFeatures();
  // Duplicate responses to exercise the tie-breaking.
  for (size_t i = 0; i < a.keypoints.size(); ++i)
    a.keypoints[i].response = static_cast<float>(i % 5);
  ImageFeatures b;
  for (size_t i = a.keypoints.size(); i-- > 0;) b.keypoints.push_back(a.keypoints[i]);
  cv::flip(a.descriptors, b.descriptors, 0);
  ASSERT_TRUE(SortAndSelectFeatures({400, 400}, 0, SpatialSelection::kNone, 1, 1, 0.9, &a).ok());
  ASSERT_TRUE(SortAndSelectFeatures({400, 400}, 0, SpatialSelection::kNone, 1, 1, 0.9, &b).ok());
  EXPECT_TRUE(SameBytes(a, b));
  ImageFeatures bad = ClusteredFeatures();
  bad.descriptors = bad.descriptors.rowRange(0, 3).clone();
  EXPECT_EQ(SortAndSelectFeatures({400, 400}, 0, SpatialSelection::kNone, 1, 1, 0.9, &bad).code(),
            StatusCode::kInvalidArgument);
}

TEST(FeatureExtractor, NamesRoundTrip) {
  for (FeatureType t : {FeatureType::kSurf, FeatureType::kSift, FeatureType::kRootSift,
                        FeatureType::kOrb, FeatureType::kAkaze}) {
    auto parsed = FeatureTypeFromName(FeatureTypeName(t));
    ASSERT_TRUE(parsed.ok());
    EXPECT_EQ(*parsed, t);
  }
  EXPECT_FALSE(FeatureTypeFromName("brisk").ok());
  EXPECT_FALSE(SpatialSelectionFromName("random").ok());
  EXPECT_FALSE(DescriptorTypeFromName("int16").ok());
}

}  // namespace
}  // namespace helimap::features
