// Tests of the in-house SURF: option checks, OpenCV threshold semantics on blobs whose response is
// derived by hand, repeatability and matching under rotation and scale, determinism across thread
// counts.

#include "features/surf.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <vector>

namespace helimap::features {
namespace {

// Synthetic "terrain": smooth albedo, mid-frequency mottling and rocks/pebbles of many sizes and
// both contrasts, slightly blurred so that it is band-limited (rotations then resample cleanly).
cv::Mat MakeTerrain(int width, int height, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat low(height / 24 + 2, width / 24 + 2, CV_32F);
  rng.fill(low, cv::RNG::UNIFORM, 70, 180);
  cv::Mat base;
  cv::resize(low, base, cv::Size(width, height), 0, 0, cv::INTER_CUBIC);
  cv::Mat mid(height / 5 + 2, width / 5 + 2, CV_32F);
  rng.fill(mid, cv::RNG::NORMAL, 0, 10);
  cv::Mat mid_up;
  cv::resize(mid, mid_up, cv::Size(width, height), 0, 0, cv::INTER_CUBIC);
  base += mid_up;
  cv::Mat img;
  base.convertTo(img, CV_8U);
  const int rocks = width * height / 700;
  for (int i = 0; i < rocks; ++i) {
    const cv::Point2f c(rng.uniform(0.f, static_cast<float>(width)),
                        rng.uniform(0.f, static_cast<float>(height)));
    const double r = std::exp(rng.uniform(std::log(1.5), std::log(12.0)));
    const double aspect = rng.uniform(0.5, 1.0);
    const double delta = (rng.uniform(0, 2) == 0 ? -1 : 1) * rng.uniform(30.0, 90.0);
    const int shift = 4;
    const cv::Point ci(cvRound(c.x * (1 << shift)), cvRound(c.y * (1 << shift)));
    const cv::Size axes(cvRound(r * (1 << shift)), cvRound(r * aspect * (1 << shift)));
    const int x = std::clamp(cvRound(c.x), 0, width - 1),
              y = std::clamp(cvRound(c.y), 0, height - 1);
    const double v = std::clamp(img.at<uint8_t>(y, x) + delta, 0.0, 255.0);
    cv::ellipse(img, ci, axes, rng.uniform(0.0, 180.0), 0, 360, cv::Scalar(v), cv::FILLED,
                cv::LINE_AA, shift);
  }
  cv::GaussianBlur(img, img, cv::Size(0, 0), 0.8);
  return img;
}

SurfOptions DefaultsWithThreshold(double threshold) {
  SurfOptions o;
  o.hessian_threshold = threshold;
  return o;
}

TEST(Surf, DefaultOptionsPassCheck) { EXPECT_TRUE(SurfOptions().Check().ok()); }

TEST(Surf, CheckRejectsEachBadFieldByName) {
  struct Case {
    SurfOptions options;
    const char* field;
  };
  std::vector<Case> cases(6);
  cases[0].options.hessian_threshold = -1.0;
  cases[0].field = "hessian_threshold";
  cases[1].options.hessian_threshold = std::nan("");
  cases[1].field = "hessian_threshold";
  cases[2].options.num_octaves = 0;
  cases[2].field = "num_octaves";
  cases[3].options.num_octaves = 9;
  cases[3].field = "num_octaves";
  cases[4].options.num_octave_layers = 0;
  cases[4].field = "num_octave_layers";
  cases[5].options.num_threads = -2;
  cases[5].field = "num_threads";
  for (const Case& c : cases) {
    const Status s = c.options.Check();
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << c.field;
    EXPECT_NE(s.message().find(c.field), std::string::npos) << s.message();
  }
}

TEST(Surf, RejectsBadImagesAndMasks) {
  std::vector<cv::KeyPoint> kps;
  cv::Mat desc;
  const SurfOptions o;
  EXPECT_EQ(DetectAndComputeSurf(cv::Mat(), o, &kps, &desc).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(
      DetectAndComputeSurf(cv::Mat(64, 64, CV_8UC3, cv::Scalar::all(9)), o, &kps, &desc).code(),
      StatusCode::kInvalidArgument);
  EXPECT_EQ(DetectAndComputeSurf(cv::Mat(64, 64, CV_16UC1, cv::Scalar(9)), o, &kps, &desc).code(),
            StatusCode::kInvalidArgument);
  const cv::Mat img = MakeTerrain(64, 64, 1);
  EXPECT_EQ(DetectAndComputeSurf(img, o, &kps, &desc, cv::Mat(32, 64, CV_8UC1)).code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(DetectAndComputeSurf(img, o, &kps, &desc, cv::Mat(64, 64, CV_32FC1)).code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(DetectAndComputeSurf(img, o, nullptr, &desc).code(), StatusCode::kInvalidArgument);
  SurfOptions bad;
  bad.num_octaves = 0;
  EXPECT_EQ(DetectAndComputeSurf(img, bad, &kps, &desc).code(), StatusCode::kInvalidArgument);
  std::vector<cv::KeyPoint> given = {cv::KeyPoint(10.f, 10.f, 0.f)};
  EXPECT_EQ(ComputeSurfDescriptors(img, o, &given, &desc).code(), StatusCode::kInvalidArgument);
  given = {cv::KeyPoint(std::nanf(""), 10.f, 12.f)};
  EXPECT_EQ(ComputeSurfDescriptors(img, o, &given, &desc).code(), StatusCode::kInvalidArgument);
}

TEST(Surf, TinyAndFlatImagesGiveNoKeypointsWithoutCrashing) {
  std::vector<cv::KeyPoint> kps;
  cv::Mat desc;
  for (const cv::Size size : {cv::Size(1, 1), cv::Size(8, 8), cv::Size(1, 200), cv::Size(30, 20)}) {
    cv::Mat img(size, CV_8UC1);
    cv::randu(img, 0, 256);
    ASSERT_TRUE(DetectAndComputeSurf(img, DefaultsWithThreshold(0.0), &kps, &desc).ok());
    EXPECT_EQ(desc.rows, static_cast<int>(kps.size()));
  }
  const cv::Mat flat(200, 200, CV_8UC1, cv::Scalar(128));
  ASSERT_TRUE(DetectAndComputeSurf(flat, DefaultsWithThreshold(0.0), &kps, &desc).ok());
  EXPECT_TRUE(kps.empty());
}

// A square of side 7 and contrast C on a uniform background, centred on pixel (cx, cy). At the
// centre Dxy = 0 by symmetry. For the 21x21 filter (OpenCV's rounding of the 9x9 pattern: lobes
// 7 wide and 11 tall) the middle Dxx lobe holds the whole square and the side lobes none of it, so
//   Dxx = (S_left - 2 S_mid + S_right) / 77 = 2 * 49 * C / 77 = 19600 / 77 for C = 200,
// likewise Dyy, and det = (19600 / 77)^2 = 64793.4. The 15x15 (det = (56 C / 45)^2 = 61947) and
// 27x27 ((98 C / 135)^2) filters respond less, so the blob is found in layer 2 (side 21) with
// exactly this response. The paper's normalization by the whole filter area (441) would give 33x
// less; an unnormalized one 5929x more.
cv::Mat SquareBlob(int value, int background, int cx, int cy) {
  cv::Mat img(96, 96, CV_8UC1, cv::Scalar(background));
  img(cv::Rect(cx - 3, cy - 3, 7, 7)).setTo(cv::Scalar(value));
  return img;
}

const cv::KeyPoint* FindNear(const std::vector<cv::KeyPoint>& kps, cv::Point2f p, float radius) {
  const cv::KeyPoint* best = nullptr;
  float best_d = radius;
  for (const auto& kp : kps) {
    const float d = static_cast<float>(cv::norm(kp.pt - p));
    if (d <= best_d) {
      best_d = d;
      best = &kp;
    }
  }
  return best;
}

TEST(Surf, ResponseOfASquareBlobIsOpenCvsNormalizedDeterminant) {
  const double predicted = (19600.0 / 77.0) * (19600.0 / 77.0);
  for (const bool dark : {true, false}) {
    const cv::Mat img = dark ? SquareBlob(55, 255, 47, 45) : SquareBlob(220, 20, 47, 45);
    std::vector<cv::KeyPoint> kps;
    ASSERT_TRUE(DetectAndComputeSurf(img, DefaultsWithThreshold(1000.0), &kps, nullptr).ok());
    const cv::KeyPoint* kp = FindNear(kps, cv::Point2f(47.f, 45.f), 0.5f);
    ASSERT_NE(kp, nullptr) << "dark=" << dark << ", " << kps.size() << " keypoints";
    EXPECT_NEAR(kp->response, predicted, predicted * 1e-5);
    EXPECT_EQ(kp->octave, 0);
    EXPECT_NEAR(kp->size, 21.f, 3.f);  // Sub-scale refinement moves it towards 15 (close second).
    EXPECT_EQ(kp->class_id, dark ? 1 : -1);  // Sign of the Laplacian: +1 for a dark blob.

    // The threshold is a strict lower bound on exactly this number.
    ASSERT_TRUE(
        DetectAndComputeSurf(img, DefaultsWithThreshold(predicted * 0.999), &kps, nullptr).ok());
    EXPECT_NE(FindNear(kps, cv::Point2f(47.f, 45.f), 0.5f), nullptr);
    ASSERT_TRUE(
        DetectAndComputeSurf(img, DefaultsWithThreshold(predicted * 1.001), &kps, nullptr).ok());
    EXPECT_EQ(FindNear(kps, cv::Point2f(47.f, 45.f), 0.5f), nullptr);
  }
}

// Integral sums are kept modulo 2^32. Near the bottom-right corner of a bright 4200x4200 image
// they exceed 2^32 (255 * 4200^2 = 4.5e9), where the blob must still get exactly its predicted
// response and the same descriptor as in a small image.
TEST(Surf, ExactBeyondThirtyTwoBitIntegralSums) {
  const double predicted = (19600.0 / 77.0) * (19600.0 / 77.0);
  cv::Mat big(4200, 4200, CV_8UC1, cv::Scalar(255));
  SquareBlob(55, 255, 47, 45).copyTo(big(cv::Rect(4200 - 96, 4200 - 96, 96, 96)));
  SurfOptions o = DefaultsWithThreshold(1000.0);
  o.num_octaves = 1;
  std::vector<cv::KeyPoint> kps_big, kps_small;
  cv::Mat desc_big, desc_small;
  ASSERT_TRUE(DetectAndComputeSurf(big, o, &kps_big, &desc_big).ok());
  ASSERT_TRUE(DetectAndComputeSurf(SquareBlob(55, 255, 47, 45), o, &kps_small, &desc_small).ok());
  const cv::Point2f offset(4200 - 96, 4200 - 96);
  const cv::KeyPoint* kb = FindNear(kps_big, cv::Point2f(47.f, 45.f) + offset, 0.5f);
  const cv::KeyPoint* ks = FindNear(kps_small, cv::Point2f(47.f, 45.f), 0.5f);
  ASSERT_NE(kb, nullptr);
  ASSERT_NE(ks, nullptr);
  EXPECT_NEAR(kb->response, predicted, predicted * 1e-5);
  EXPECT_EQ(kb->size, ks->size);
  EXPECT_NEAR(kb->angle, ks->angle, 1e-3);
  const int ib = static_cast<int>(kb - kps_big.data()),
            is = static_cast<int>(ks - kps_small.data());
  EXPECT_LT(cv::norm(desc_big.row(ib), desc_small.row(is)), 1e-4);
}

// Brute-force reference of OpenCV's response for the filter of side `size` whose top-left pixel is
// (x0, y0): every lobe summed pixel by pixel, divided by its own area.
double ReferenceDet(const cv::Mat& img, int size, int x0, int y0) {
  auto r = [size](int v) { return static_cast<int>(std::lround(size * v / 9.0)); };
  auto lobe = [&](int a, int b, int c, int d) {  // x in [a, c), y in [b, d), filter coordinates.
    double sum = 0;
    for (int y = r(b); y < r(d); ++y)
      for (int x = r(a); x < r(c); ++x) sum += img.at<uint8_t>(y0 + y, x0 + x);
    return sum / ((r(c) - r(a)) * (r(d) - r(b)));
  };
  const double dxx = lobe(0, 2, 3, 7) - 2 * lobe(3, 2, 6, 7) + lobe(6, 2, 9, 7);
  const double dyy = lobe(2, 0, 7, 3) - 2 * lobe(2, 3, 7, 6) + lobe(2, 6, 7, 9);
  const double dxy = lobe(1, 1, 4, 4) - lobe(5, 1, 8, 4) - lobe(1, 5, 4, 8) + lobe(5, 5, 8, 8);
  return dxx * dyy - 0.81 * dxy * dxy;
}

// On textured terrain, each keypoint's response equals the brute-force response of a filter of
// its octave at one sample within one step of its refined position (the detected sample).
TEST(Surf, ResponsesOnTerrainEqualBruteForceReference) {
  const cv::Mat img = MakeTerrain(320, 240, 7);
  std::vector<cv::KeyPoint> kps;
  ASSERT_TRUE(DetectAndComputeSurf(img, DefaultsWithThreshold(400.0), &kps, nullptr).ok());
  ASSERT_GT(kps.size(), 100u);
  int checked = 0;
  std::vector<int> per_octave(4, 0);
  for (const auto& kp : kps) {
    if (kp.octave > 2 || per_octave[kp.octave] >= 15) continue;
    ++per_octave[kp.octave];
    const int step = 1 << kp.octave;
    bool found = false;
    for (int layer = 1; layer <= 3 && !found; ++layer) {
      const int size = (9 + 6 * layer) << kp.octave;
      // Grid samples: top-left at c * step - size / 2.
      const int c0 = cvRound((kp.pt.x - (size - 1) * 0.5 + size / 2) / step);
      const int r0 = cvRound((kp.pt.y - (size - 1) * 0.5 + size / 2) / step);
      for (int dr = -1; dr <= 1 && !found; ++dr) {
        for (int dc = -1; dc <= 1 && !found; ++dc) {
          const int x0 = (c0 + dc) * step - size / 2, y0 = (r0 + dr) * step - size / 2;
          if (x0 < 0 || y0 < 0 || x0 + size > img.cols || y0 + size > img.rows) continue;
          const double ref = ReferenceDet(img, size, x0, y0);
          if (std::abs(ref - kp.response) <= 1e-4 * std::abs(ref) + 1e-3) found = true;
        }
      }
    }
    EXPECT_TRUE(found) << "keypoint at " << kp.pt << " size " << kp.size << " octave " << kp.octave
                       << " response " << kp.response;
    ++checked;
  }
  EXPECT_GE(per_octave[0], 10);
  EXPECT_GE(per_octave[1], 5);
  EXPECT_GE(checked, 20);
}

// The threshold only gates candidates: the keypoints at threshold t are exactly those found at a
// lower threshold whose response exceeds t, in the same order; so the count falls monotonically.
TEST(Surf, ThresholdSelectsExactlyTheStrongerKeypoints) {
  const cv::Mat img = MakeTerrain(400, 300, 11);
  std::vector<cv::KeyPoint> all;
  ASSERT_TRUE(DetectAndComputeSurf(img, DefaultsWithThreshold(100.0), &all, nullptr).ok());
  size_t previous = all.size();
  for (const double t : {400.0, 1500.0, 6000.0, 20000.0}) {
    std::vector<cv::KeyPoint> kps;
    ASSERT_TRUE(DetectAndComputeSurf(img, DefaultsWithThreshold(t), &kps, nullptr).ok());
    std::vector<cv::KeyPoint> expected;
    for (const auto& kp : all) {
      if (kp.response > t) expected.push_back(kp);
    }
    ASSERT_EQ(kps.size(), expected.size()) << "threshold " << t;
    for (size_t i = 0; i < kps.size(); ++i) {
      EXPECT_EQ(kps[i].pt, expected[i].pt);
      EXPECT_EQ(kps[i].size, expected[i].size);
      EXPECT_GT(kps[i].response, t);
    }
    EXPECT_LT(kps.size(), previous) << "threshold " << t;
    previous = kps.size();
  }
  // Terrain at the two thresholds commonly used with OpenCV gives plausible counts (hundreds).
  std::vector<cv::KeyPoint> kps400, kps6000;
  ASSERT_TRUE(DetectAndComputeSurf(img, DefaultsWithThreshold(400.0), &kps400, nullptr).ok());
  ASSERT_TRUE(DetectAndComputeSurf(img, DefaultsWithThreshold(6000.0), &kps6000, nullptr).ok());
  EXPECT_GT(kps400.size(), 2 * kps6000.size());
  EXPECT_GT(kps6000.size(), 20u);
}

void ExpectIdentical(const std::vector<cv::KeyPoint>& a, const cv::Mat& da,
                     const std::vector<cv::KeyPoint>& b, const cv::Mat& db) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(0, std::memcmp(&a[i].pt, &b[i].pt, sizeof(a[i].pt))) << i;
    ASSERT_EQ(0, std::memcmp(&a[i].size, &b[i].size, sizeof(float))) << i;
    ASSERT_EQ(0, std::memcmp(&a[i].angle, &b[i].angle, sizeof(float))) << i;
    ASSERT_EQ(0, std::memcmp(&a[i].response, &b[i].response, sizeof(float))) << i;
    ASSERT_EQ(a[i].octave, b[i].octave) << i;
    ASSERT_EQ(a[i].class_id, b[i].class_id) << i;
  }
  ASSERT_EQ(da.size(), db.size());
  ASSERT_EQ(da.type(), db.type());
  for (int r = 0; r < da.rows; ++r) {
    ASSERT_EQ(0, std::memcmp(da.ptr(r), db.ptr(r), da.cols * da.elemSize())) << "row " << r;
  }
}

TEST(Surf, OutputIsByteIdenticalAcrossRunsAndThreadCounts) {
  const cv::Mat img = MakeTerrain(500, 375, 3);
  for (const bool extended : {false, true}) {
    SurfOptions o = DefaultsWithThreshold(300.0);
    o.extended = extended;
    o.num_threads = 1;
    std::vector<cv::KeyPoint> ref_kps;
    cv::Mat ref_desc;
    ASSERT_TRUE(DetectAndComputeSurf(img, o, &ref_kps, &ref_desc).ok());
    ASSERT_GT(ref_kps.size(), 200u);
    for (const int threads : {1, 2, 3, 0}) {
      o.num_threads = threads;
      std::vector<cv::KeyPoint> kps;
      cv::Mat desc;
      ASSERT_TRUE(DetectAndComputeSurf(img, o, &kps, &desc).ok());
      ExpectIdentical(ref_kps, ref_desc, kps, desc);
    }
  }
}

TEST(Surf, KeypointFieldsAndDescriptorShape) {
  const cv::Mat img = MakeTerrain(320, 240, 5);
  for (const bool extended : {false, true}) {
    for (const bool upright : {false, true}) {
      SurfOptions o = DefaultsWithThreshold(500.0);
      o.extended = extended;
      o.upright = upright;
      std::vector<cv::KeyPoint> kps;
      cv::Mat desc;
      ASSERT_TRUE(DetectAndComputeSurf(img, o, &kps, &desc).ok());
      ASSERT_GT(kps.size(), 50u);
      ASSERT_EQ(desc.rows, static_cast<int>(kps.size()));
      ASSERT_EQ(desc.cols, extended ? 128 : 64);
      ASSERT_EQ(desc.type(), CV_32F);
      std::vector<int> octaves(4, 0);
      for (int i = 0; i < desc.rows; ++i) {
        EXPECT_NEAR(cv::norm(desc.row(i)), 1.0, 1e-4);
        const cv::KeyPoint& kp = kps[i];
        EXPECT_GE(kp.size, 9.f);
        EXPECT_GT(kp.response, 500.f);
        EXPECT_TRUE(kp.class_id == 1 || kp.class_id == -1);
        EXPECT_GE(kp.pt.x, 0.f);
        EXPECT_LE(kp.pt.x, img.cols - 1.f);
        if (upright) {
          EXPECT_EQ(kp.angle, -1.f);
        } else {
          EXPECT_GE(kp.angle, 0.f);
          EXPECT_LT(kp.angle, 360.f);
        }
        if (i > 0) {
          EXPECT_GE(kps[i - 1].response, kp.response);
        }
        ++octaves[kp.octave];
      }
      EXPECT_GT(octaves[0], 0);
      EXPECT_GT(octaves[1], 0);
    }
  }
}

TEST(Surf, ComputeDescriptorsReproducesDetectAndCompute) {
  const cv::Mat img = MakeTerrain(320, 240, 9);
  for (const bool upright : {false, true}) {
    SurfOptions o = DefaultsWithThreshold(800.0);
    o.upright = upright;
    std::vector<cv::KeyPoint> kps;
    cv::Mat desc;
    ASSERT_TRUE(DetectAndComputeSurf(img, o, &kps, &desc).ok());
    std::vector<cv::KeyPoint> again = kps;
    for (auto& kp : again) kp.angle = 123.f;  // Recomputed (or set to -1).
    cv::Mat desc2;
    ASSERT_TRUE(ComputeSurfDescriptors(img, o, &again, &desc2).ok());
    ExpectIdentical(kps, desc, again, desc2);
  }
}

TEST(Surf, MaskRestrictsKeypoints) {
  const cv::Mat img = MakeTerrain(320, 240, 13);
  cv::Mat mask(img.size(), CV_8UC1, cv::Scalar(0));
  mask(cv::Rect(0, 0, 160, 240)).setTo(255);
  std::vector<cv::KeyPoint> all, masked;
  ASSERT_TRUE(DetectAndComputeSurf(img, DefaultsWithThreshold(500.0), &all, nullptr).ok());
  ASSERT_TRUE(DetectAndComputeSurf(img, DefaultsWithThreshold(500.0), &masked, nullptr, mask).ok());
  size_t left = 0;
  for (const auto& kp : all) left += cvRound(kp.pt.x) < 160 ? 1 : 0;
  EXPECT_EQ(masked.size(), left);
  for (const auto& kp : masked) EXPECT_LT(cvRound(kp.pt.x), 160);
  EXPECT_LT(masked.size(), all.size());
}

// ------------------------------------------------------------------------------------------------
// Repeatability and matching under rotation and scale.

struct TransformScore {
  int candidates = 0;  // Keypoints of image 1 whose transformed position lies well inside image 2.
  int repeated = 0;    // ... with a keypoint of image 2 at the transformed position and scale.
  int matched = 0;     // ... whose descriptor nearest neighbour in image 2 is that keypoint.
  double median_angle_error_deg = 0;
  double repeatability() const { return candidates ? double(repeated) / candidates : 0; }
  double matching_score() const { return candidates ? double(matched) / candidates : 0; }
};

// `a` maps image-1 points to image-2 points (OpenCV pixel convention); `scale` is its scale and
// `rotation_deg` the rotation applied, counter-clockwise as displayed.
TransformScore Score(const std::vector<cv::KeyPoint>& k1, const cv::Mat& d1,
                     const std::vector<cv::KeyPoint>& k2, const cv::Mat& d2, const cv::Matx23d& a,
                     double scale, double rotation_deg, cv::Size size2) {
  TransformScore score;
  std::vector<double> angle_errors;
  const int margin = 20;
  for (size_t i = 0; i < k1.size(); ++i) {
    const cv::Point2d p(k1[i].pt.x, k1[i].pt.y);
    const cv::Point2d q(a(0, 0) * p.x + a(0, 1) * p.y + a(0, 2),
                        a(1, 0) * p.x + a(1, 1) * p.y + a(1, 2));
    if (q.x < margin || q.y < margin || q.x > size2.width - margin || q.y > size2.height - margin)
      continue;
    const double size_expected = k1[i].size * scale;
    if (size_expected < 10.0) continue;  // Would fall below the smallest filter of image 2.
    ++score.candidates;
    // Geometrically corresponding keypoint: close in position (relative to its scale) and size.
    int best = -1;
    double best_d = 1e9;
    for (size_t j = 0; j < k2.size(); ++j) {
      const double ratio = k2[j].size / size_expected;
      if (ratio < 0.7 || ratio > 1.4) continue;
      const double d = cv::norm(cv::Point2d(k2[j].pt.x, k2[j].pt.y) - q);
      if (d < best_d) {
        best_d = d;
        best = static_cast<int>(j);
      }
    }
    const double tolerance = std::max(1.5, 0.1 * size_expected);
    if (best < 0 || best_d > tolerance) continue;
    ++score.repeated;
    if (k1[i].angle >= 0 && k2[best].angle >= 0) {
      double err = std::fmod(k2[best].angle - (k1[i].angle - rotation_deg) + 720.0, 360.0);
      if (err > 180) err = 360 - err;
      angle_errors.push_back(err);
    }
    int nn = -1;
    double nn_d = 1e9;
    for (int j = 0; j < d2.rows; ++j) {
      const double d = cv::norm(d1.row(static_cast<int>(i)), d2.row(j), cv::NORM_L2SQR);
      if (d < nn_d) {
        nn_d = d;
        nn = j;
      }
    }
    // Correct if the nearest neighbour is at the right place (not necessarily the very same
    // keypoint when two overlap).
    if (nn >= 0 && cv::norm(cv::Point2d(k2[nn].pt.x, k2[nn].pt.y) - q) <= tolerance)
      ++score.matched;
  }
  if (!angle_errors.empty()) {
    std::nth_element(angle_errors.begin(), angle_errors.begin() + angle_errors.size() / 2,
                     angle_errors.end());
    score.median_angle_error_deg = angle_errors[angle_errors.size() / 2];
  }
  return score;
}

class SurfTransformTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { image_ = new cv::Mat(MakeTerrain(400, 400, 21)); }
  static void TearDownTestSuite() {
    delete image_;
    image_ = nullptr;
  }

  static TransformScore RotationScore(double deg, const SurfOptions& o) {
    const cv::Point2f centre((image_->cols - 1) / 2.f, (image_->rows - 1) / 2.f);
    const cv::Mat m = cv::getRotationMatrix2D(centre, deg, 1.0);
    cv::Mat rotated;
    cv::warpAffine(*image_, rotated, m, image_->size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
    return Run(*image_, rotated, cv::Matx23d(m), 1.0, deg, o);
  }

  static TransformScore ScaleScore(double factor, const SurfOptions& o) {
    cv::Mat scaled;
    cv::resize(*image_, scaled, cv::Size(), factor, factor,
               factor < 1 ? cv::INTER_AREA : cv::INTER_CUBIC);
    const cv::Matx23d a(factor, 0, 0.5 * factor - 0.5, 0, factor, 0.5 * factor - 0.5);
    return Run(*image_, scaled, a, factor, 0.0, o);
  }

  static TransformScore Run(const cv::Mat& img1, const cv::Mat& img2, const cv::Matx23d& a,
                            double scale, double deg, const SurfOptions& o) {
    std::vector<cv::KeyPoint> k1, k2;
    cv::Mat d1, d2;
    EXPECT_TRUE(DetectAndComputeSurf(img1, o, &k1, &d1).ok());
    EXPECT_TRUE(DetectAndComputeSurf(img2, o, &k2, &d2).ok());
    // Keep image 1's circle that stays inside image 2 after rotation.
    std::vector<cv::KeyPoint> k1c;
    cv::Mat d1c;
    const cv::Point2f centre((img1.cols - 1) / 2.f, (img1.rows - 1) / 2.f);
    for (size_t i = 0; i < k1.size(); ++i) {
      if (cv::norm(k1[i].pt - centre) > 0.45 * img1.cols) continue;
      k1c.push_back(k1[i]);
      d1c.push_back(d1.row(static_cast<int>(i)));
    }
    return Score(k1c, d1c, k2, d2, a, scale, deg, img2.size());
  }

  static cv::Mat* image_;
};
cv::Mat* SurfTransformTest::image_ = nullptr;

TEST_F(SurfTransformTest, RepeatableAndMatchableUnderRotation) {
  const SurfOptions o = DefaultsWithThreshold(1000.0);
  for (const double deg : {0.0, 20.0, 45.0, 90.0, 135.0, 180.0}) {
    const TransformScore s = RotationScore(deg, o);
    SCOPED_TRACE(testing::Message()
                 << "rotation " << deg << " deg: candidates " << s.candidates << " repeatability "
                 << s.repeatability() << " matching score " << s.matching_score()
                 << " median angle error " << s.median_angle_error_deg);
    ASSERT_GT(s.candidates, 150);
    // Measured: repeatability >= 0.75, matching score >= 0.64 (worst at 45 degrees, where box
    // filters are least isotropic), median angle error <= 7.3 degrees. A wrong angle convention
    // or a descriptor not rotated with it drops the matching score to ~0 at 90 degrees.
    EXPECT_GT(s.repeatability(), 0.65);
    EXPECT_GT(s.matching_score(), 0.55);
    EXPECT_LT(s.median_angle_error_deg, 10.0);
  }
}

TEST_F(SurfTransformTest, UprightDescriptorsFailUnderRotationButNotWithout) {
  // Shows that the rotation test above depends on the orientation assignment: without it the
  // matching score collapses at 90 degrees while it stays high at 0.
  SurfOptions o = DefaultsWithThreshold(1000.0);
  o.upright = true;
  const TransformScore still = RotationScore(0.0, o);
  const TransformScore turned = RotationScore(90.0, o);
  EXPECT_GT(still.matching_score(), 0.7);
  EXPECT_LT(turned.matching_score(), 0.2);
}

TEST_F(SurfTransformTest, RepeatableAndMatchableUnderScale) {
  const SurfOptions o = DefaultsWithThreshold(1000.0);
  for (const double factor : {0.5, 0.7, 1.4, 2.0}) {
    const TransformScore s = ScaleScore(factor, o);
    SCOPED_TRACE(testing::Message()
                 << "scale " << factor << ": candidates " << s.candidates << " repeatability "
                 << s.repeatability() << " matching score " << s.matching_score());
    // Measured: repeatability >= 0.68, matching score >= 0.62, median angle error <= 1.5 deg.
    ASSERT_GT(s.candidates, 50);
    EXPECT_GT(s.repeatability(), 0.58);
    EXPECT_GT(s.matching_score(), 0.52);
    EXPECT_LT(s.median_angle_error_deg, 4.0);
  }
}

}  // namespace
}  // namespace helimap::features
