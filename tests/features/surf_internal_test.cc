// Tests of the SURF internals against brute-force references: the sub-pixel box sampler (exact
// area integrals, border handling, large images), the polynomial atan2, the orientation window and
// the M-SURF descriptor layout on images whose answer is known in closed form.

#include "features/surf_internal.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <vector>

namespace helimap::features::surf_internal {
namespace {

// Exact mean of `img` over [x0, x1) x [y0, y1) in integral-image coordinates (pixel k covers
// [k, k + 1)), by summing pixel overlaps.
double ReferenceBoxMean(const cv::Mat& img, double x0, double y0, double x1, double y1) {
  double sum = 0.0;
  for (int y = static_cast<int>(std::floor(y0)); y < std::ceil(y1); ++y) {
    const double oy = std::min<double>(y + 1, y1) - std::max<double>(y, y0);
    if (oy <= 0) continue;
    for (int x = static_cast<int>(std::floor(x0)); x < std::ceil(x1); ++x) {
      const double ox = std::min<double>(x + 1, x1) - std::max<double>(x, x0);
      if (ox <= 0) continue;
      sum += ox * oy * img.at<uint8_t>(y, x);
    }
  }
  return sum / ((x1 - x0) * (y1 - y0));
}

// What SampleBoxMeans documents: a square of side `side` centred at (x, y) (OpenCV convention),
// shifted inside the image, its side cut to the image.
double ReferenceSample(const cv::Mat& img, double x, double y, double side) {
  const double sx = std::min<double>(side, img.cols), sy = std::min<double>(side, img.rows);
  const double x0 = std::clamp(x + 0.5 - sx / 2, 0.0, img.cols - sx);
  const double y0 = std::clamp(y + 0.5 - sy / 2, 0.0, img.rows - sy);
  return ReferenceBoxMean(img, x0, y0, x0 + sx, y0 + sy);
}

cv::Mat RandomImage(int w, int h, uint64_t seed) {
  cv::Mat img(h, w, CV_8UC1);
  cv::RNG rng(seed);
  rng.fill(img, cv::RNG::UNIFORM, 0, 256);
  return img;
}

TEST(SurfInternal, BoxSamplerEqualsExactAreaIntegrals) {
  const cv::Mat img = RandomImage(97, 61, 1);
  IntegralImage integral;
  BuildIntegralImage(img, &integral);
  cv::RNG rng(2);
  // Sub-pixel centres, inside and past every border, sides below one pixel to larger than the
  // image; an odd count exercises the four-box loop and its scalar remainder.
  for (const float side : {0.3f, 1.0f, 1.7f, 4.25f, 13.6f, 70.0f, 150.0f}) {
    std::vector<float> xs, ys;
    for (int k = 0; k < 203; ++k) {
      xs.push_back(rng.uniform(-20.f, 117.f));
      ys.push_back(rng.uniform(-20.f, 81.f));
    }
    std::vector<float> mean(xs.size(), -1.f);
    SampleBoxMeans(integral, xs.data(), ys.data(), static_cast<int>(xs.size()), side, mean.data());
    for (size_t k = 0; k < xs.size(); ++k) {
      const double ref = ReferenceSample(img, xs[k], ys[k], side);
      ASSERT_NEAR(mean[k], ref, 2e-3 + 2e-5 * ref)
          << "side " << side << " centre (" << xs[k] << ", " << ys[k] << ")";
    }
  }
}

TEST(SurfInternal, BoxSamplerIsExactOnIntegerBoxesOfHugeImages) {
  // Integral sums of a bright 5000x5000 image wrap around 2^32 several times; integer boxes must
  // still give exactly the mean of their pixels, and non-finite centres must not read outside.
  cv::Mat img(5000, 5000, CV_8UC1, cv::Scalar(250));
  img(cv::Rect(4990, 4990, 4, 4)).setTo(cv::Scalar(10));
  IntegralImage integral;
  BuildIntegralImage(img, &integral);
  // Side 4 centred at pixel centre 4991.5 covers pixels 4990..4993: all 10. Side 6 adds a ring of
  // 250s: (16 * 10 + 20 * 250) / 36.
  const float xs[3] = {4991.5f, 4991.5f, std::nanf("")};
  const float ys[3] = {4991.5f, 4991.5f, std::numeric_limits<float>::infinity()};
  float mean4[3], mean6[3];
  SampleBoxMeans(integral, xs, ys, 3, 4.0f, mean4);
  SampleBoxMeans(integral, xs, ys, 3, 6.0f, mean6);
  EXPECT_EQ(mean4[0], 10.0f);
  EXPECT_FLOAT_EQ(mean6[1], (16 * 10 + 20 * 250) / 36.0f);
  EXPECT_GE(mean4[2], 0.0f);  // Some in-image box, no crash.
  EXPECT_LE(mean4[2], 250.0f);
}

TEST(SurfInternal, PolynomialAtan2IsAccurateInEveryQuadrant) {
  double worst = 0.0;
  for (int k = 0; k < 3600; ++k) {
    const double a = -M_PI + (k + 0.37) * (2 * M_PI / 3600);
    for (const double r : {1e-3, 1.0, 300.0}) {
      const double got = Atan2(r * std::sin(a), r * std::cos(a));
      double err = std::abs(got - a);
      err = std::min(err, 2 * M_PI - err);
      worst = std::max(worst, err);
    }
  }
  EXPECT_LT(worst, 2e-5);
  EXPECT_EQ(Atan2(0.0, 0.0), 0.0);
  EXPECT_NEAR(Atan2(0.0, -1.0), M_PI, 1e-9);
}

// A linear ramp I = 128 + g * ((x - cx) cos t + (y - cy) sin t), t measured from +x towards +y:
// every Haar response points along t, so the dominant orientation is t.
cv::Mat Ramp(int size, double t_rad, double g) {
  cv::Mat img(size, size, CV_8UC1);
  const double c = (size - 1) / 2.0;
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x) {
      const double v = 128 + g * ((x - c) * std::cos(t_rad) + (y - c) * std::sin(t_rad));
      img.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(std::lround(v));
    }
  }
  return img;
}

TEST(SurfInternal, OrientationOfARampIsItsGradientDirection) {
  for (const double deg : {0.0, 17.0, 90.0, 133.0, 200.0, 271.0, 333.0}) {
    const double t = deg * M_PI / 180.0;
    const cv::Mat img = Ramp(121, t, 0.8);
    IntegralImage integral;
    BuildIntegralImage(img, &integral);
    for (const double s : {1.2, 2.0, 4.4}) {
      double c = 0, sn = 0;
      const double angle = DominantOrientation(integral, 60.3, 59.8, s, &c, &sn);
      double err = std::abs(std::remainder(angle - t, 2 * M_PI));
      EXPECT_LT(err, 1.5 * M_PI / 180.0) << deg << " deg, s " << s;
      EXPECT_NEAR(c * c + sn * sn, 1.0, 1e-9);
      EXPECT_NEAR(std::atan2(sn, c), angle, 1e-4);
    }
  }
  // Flat image: no response, angle 0, direction +x.
  const cv::Mat flat(64, 64, CV_8UC1, cv::Scalar(77));
  IntegralImage integral;
  BuildIntegralImage(flat, &integral);
  double c = 0, sn = 1;
  EXPECT_EQ(DominantOrientation(integral, 32, 32, 2.0, &c, &sn), 0.0);
  EXPECT_EQ(c, 1.0);
  EXPECT_EQ(sn, 0.0);
}

TEST(SurfInternal, DescriptorOfARampFollowsTheWindowAxes) {
  // On a ramp along t, a window aligned with t sees only dx > 0: in every sub-region
  // sum dx = sum |dx| > 0 and sum dy = sum |dy| = 0 (up to rounding of the 8-bit ramp); the
  // sub-region weights fall off from the centre symmetrically (M-SURF's 1.5-sigma grid Gaussian).
  // A window turned by 90 degrees sees the ramp across it: dy takes the role of dx, negated.
  const double t = 0.6;
  const cv::Mat img = Ramp(161, t, 1.0);
  IntegralImage integral;
  BuildIntegralImage(img, &integral);
  float vec[64], turned[64];
  DescribeWindow(integral, 80.0, 80.0, 2.0, std::cos(t), std::sin(t), false, vec);
  DescribeWindow(integral, 80.0, 80.0, 2.0, std::cos(t + M_PI / 2), std::sin(t + M_PI / 2), false,
                 turned);
  double norm = 0;
  for (float v : vec) norm += v * v;
  EXPECT_NEAR(norm, 1.0, 1e-5);
  for (int cell = 0; cell < 16; ++cell) {
    const float* v = vec + 4 * cell;
    EXPECT_GT(v[0], 0.1f) << cell;
    EXPECT_NEAR(v[0], v[2], 1e-3) << cell;
    EXPECT_NEAR(v[1], 0.0f, 0.02f) << cell;
    EXPECT_NEAR(v[3], 0.0f, 0.03f) << cell;
    const float* u = turned + 4 * cell;
    EXPECT_NEAR(u[1], -v[0], 0.02f) << cell;
    EXPECT_NEAR(u[0], 0.0f, 0.02f) << cell;
  }
  // Corner sub-regions weigh less than central ones, symmetric ones alike.
  EXPECT_LT(vec[4 * 0], 0.8f * vec[4 * 5]);
  EXPECT_NEAR(vec[4 * 0], vec[4 * 15], 0.02f);
  EXPECT_NEAR(vec[4 * 5], vec[4 * 10], 0.02f);
}

TEST(SurfInternal, ExtendedDescriptorSplitsBySign) {
  // On a ramp every dy is ~0 (sign >= 0 for exact zeros): the dx terms land in the "dy >= 0" half
  // unless rounding makes dy slightly negative; the "dx < 0" half of the dy terms stays empty.
  const double t = 0.0;
  const cv::Mat img = Ramp(161, t, 1.0);
  IntegralImage integral;
  BuildIntegralImage(img, &integral);
  float vec[128];
  DescribeWindow(integral, 80.0, 80.0, 2.0, 1.0, 0.0, true, vec);
  for (int cell = 0; cell < 16; ++cell) {
    const float* v = vec + 8 * cell;
    EXPECT_GT(v[0] + v[2], 0.05f) << cell;        // Sum of dx over both signs of dy.
    EXPECT_NEAR(v[0] + v[2], v[1] + v[3], 1e-4);  // All dx positive.
    EXPECT_EQ(v[6], 0.0f) << cell;                // No dy where dx < 0.
    EXPECT_EQ(v[7], 0.0f) << cell;
  }
}

}  // namespace
}  // namespace helimap::features::surf_internal
