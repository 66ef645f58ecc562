#include "features/colmap_convert.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace helimap::features {
namespace {

TEST(ColmapConvert, PixelConventionShiftsByHalfAPixel) {
  EXPECT_EQ(ToColmapPixel({0.f, 0.f}), cv::Point2f(0.5f, 0.5f));
  EXPECT_EQ(FromColmapPixel({10.5f, 3.5f}), cv::Point2f(10.f, 3.f));
  EXPECT_EQ(FromColmapPixel(ToColmapPixel({12.25f, 7.75f})), cv::Point2f(12.25f, 7.75f));
}

TEST(ColmapConvert, KeypointsRoundTripWithScaleAndOrientation) {
  const std::vector<cv::KeyPoint> in = {cv::KeyPoint({10.f, 20.f}, 8.f, 30.f, 5.f, 1, 1),
                                        cv::KeyPoint({0.f, 0.f}, 3.f, 270.f),
                                        cv::KeyPoint({5.f, 6.f}, 4.f, -1.f)};
  const std::vector<ColmapKeypoint> colmap = ToColmapKeypoints(in);
  ASSERT_EQ(colmap.size(), 3u);
  EXPECT_FLOAT_EQ(colmap[0].x, 10.5f);
  EXPECT_FLOAT_EQ(colmap[0].y, 20.5f);
  // scale 4, 30 degrees.
  EXPECT_NEAR(colmap[0].a11, 4.0 * std::cos(M_PI / 6), 1e-5);
  EXPECT_NEAR(colmap[0].a12, -4.0 * std::sin(M_PI / 6), 1e-5);
  EXPECT_NEAR(colmap[0].a21, 4.0 * std::sin(M_PI / 6), 1e-5);
  EXPECT_NEAR(colmap[0].a22, 4.0 * std::cos(M_PI / 6), 1e-5);
  const std::vector<cv::KeyPoint> back = FromColmapKeypoints(colmap);
  ASSERT_EQ(back.size(), 3u);
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_NEAR(back[i].pt.x, in[i].pt.x, 1e-5);
    EXPECT_NEAR(back[i].pt.y, in[i].pt.y, 1e-5);
    EXPECT_NEAR(back[i].size, in[i].size, 1e-4);
    EXPECT_NEAR(back[i].angle, in[i].angle, 1e-3);
  }
  EXPECT_NEAR(back[2].angle, 0.0f, 1e-5);  // Unoriented -> 0.
  EXPECT_NEAR(back[2].size, 4.0f, 1e-5);
}

TEST(ColmapConvert, SiftDescriptorsBecomeColmapUint8) {
  cv::Mat d(3, 128, CV_32F, cv::Scalar(0));
  d.at<float>(0, 5) = 7.0f;  // One element: normalized 1 -> 512 -> clamped 255.
  d.row(1).setTo(2.0f);      // 128 equal: 1/sqrt(128) * 512 = 45.25 -> 45.
  d.at<float>(2, 0) = 3.0f;  // (3, 4) / 5 -> 0.6 * 512 = 307 -> 255, 0.8 -> 255.
  d.at<float>(2, 1) = 4.0f;
  auto u = ToColmapDescriptors(d, DescriptorType::kFloat32);
  ASSERT_TRUE(u.ok()) << u.status().ToString();
  ASSERT_EQ(u->type(), CV_8U);
  ASSERT_EQ(u->cols, 128);
  EXPECT_EQ(u->at<uint8_t>(0, 5), 255);
  EXPECT_EQ(u->at<uint8_t>(0, 6), 0);
  EXPECT_EQ(u->at<uint8_t>(1, 77), 45);
  EXPECT_EQ(u->at<uint8_t>(2, 0), 255);
  cv::Mat small(1, 128, CV_32F, cv::Scalar(0));
  small.at<float>(0, 0) = 0.1f;
  small.at<float>(0, 1) = 1.0f;  // 0.1 / |(0.1, 1)| * 512 = 50.9 -> 51.
  auto s = ToColmapDescriptors(small, DescriptorType::kFloat32);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->at<uint8_t>(0, 0), 51);

  cv::Mat bytes(2, 128, CV_8U, cv::Scalar(9));
  auto copied = ToColmapDescriptors(bytes, DescriptorType::kUint8);
  ASSERT_TRUE(copied.ok());
  EXPECT_EQ(cv::norm(*copied, bytes, cv::NORM_INF), 0.0);
}

TEST(ColmapConvert, OtherDescriptorsAreUnsupported) {
  EXPECT_EQ(ToColmapDescriptors(cv::Mat(2, 64, CV_32F, cv::Scalar(0)), DescriptorType::kFloat32)
                .status()
                .code(),
            StatusCode::kUnsupported);
  cv::Mat negative(1, 128, CV_32F, cv::Scalar(0));
  negative.at<float>(0, 3) = -0.5f;
  EXPECT_EQ(ToColmapDescriptors(negative, DescriptorType::kFloat32).status().code(),
            StatusCode::kUnsupported);
  EXPECT_EQ(ToColmapDescriptors(cv::Mat(2, 32, CV_8U, cv::Scalar(0)), DescriptorType::kBinary)
                .status()
                .code(),
            StatusCode::kUnsupported);
  EXPECT_EQ(ToColmapDescriptors(cv::Mat(2, 128, CV_8U, cv::Scalar(0)), DescriptorType::kFloat32)
                .status()
                .code(),
            StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace helimap::features
