#include "features/image_preprocessing.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <set>
#include <vector>

#include "tests/features/test_images.h"

namespace helimap::features {
namespace {

cv::Mat LowContrastGray8() {
  cv::Mat gray;
  cv::cvtColor(testing::TexturedImage(160, 120, 3), gray, cv::COLOR_BGR2GRAY);
  cv::Mat low;
  gray.convertTo(low, CV_8U, 0.2, 90);  // Levels squeezed into about 90..141.
  return low;
}

int DistinctLevels(const cv::Mat& gray8) {
  std::set<int> levels;
  for (int y = 0; y < gray8.rows; ++y) {
    for (int x = 0; x < gray8.cols; ++x) levels.insert(gray8.at<uint8_t>(y, x));
  }
  return static_cast<int>(levels.size());
}

TEST(ImagePreprocessing, DefaultClaheParamsPassCheck) {
  EXPECT_TRUE(ClaheParams().Check().ok());
  ClaheParams bad;
  bad.clip_limit = 0;
  EXPECT_NE(bad.Check().message().find("clip_limit"), std::string::npos);
  bad = ClaheParams();
  bad.tile_rows = 0;
  EXPECT_NE(bad.Check().message().find("tile_rows"), std::string::npos);
}

TEST(ImagePreprocessing, GlobalLumaOnGray8EqualsOpenCvEqualizeHist) {
  const cv::Mat gray = LowContrastGray8();
  auto equalized = EqualizeImage(gray, Equalization::kGlobalLuma);
  ASSERT_TRUE(equalized.ok()) << equalized.status().ToString();
  cv::Mat reference;
  cv::equalizeHist(gray, reference);
  EXPECT_EQ(cv::norm(*equalized, reference, cv::NORM_INF), 0.0);
  double lo = 0;
  double hi = 0;
  cv::minMaxLoc(*equalized, &lo, &hi);
  EXPECT_EQ(lo, 0.0);
  EXPECT_EQ(hi, 255.0);
}

TEST(ImagePreprocessing, GlobalLumaOnGray16SpreadsANarrowRangeBeforeReduction) {
  cv::Mat gray8 = LowContrastGray8();
  cv::Mat gray16;
  // A 16-bit image whose values occupy only 4000..4800: reduced to 8 bits directly it would
  // keep about 3 grey levels.
  gray8.convertTo(gray16, CV_16U, 16.0, 2500);
  auto direct = ToGray8(gray16);
  ASSERT_TRUE(direct.ok());
  EXPECT_LE(DistinctLevels(*direct), 5);
  auto equalized = EqualizeImage(gray16, Equalization::kGlobalLuma);
  ASSERT_TRUE(equalized.ok()) << equalized.status().ToString();
  EXPECT_EQ(equalized->type(), CV_16UC1);
  double lo = 0;
  double hi = 0;
  cv::minMaxLoc(*equalized, &lo, &hi);
  EXPECT_EQ(lo, 0.0);
  EXPECT_EQ(hi, 65535.0);
  // Monotone: the order of the input levels is kept.
  for (int i = 0; i + 1 < gray16.cols; ++i) {
    const uint16_t a = gray16.at<uint16_t>(10, i);
    const uint16_t b = gray16.at<uint16_t>(10, i + 1);
    const uint16_t ea = equalized->at<uint16_t>(10, i);
    const uint16_t eb = equalized->at<uint16_t>(10, i + 1);
    if (a < b) {
      EXPECT_LE(ea, eb);
    }
    if (a == b) {
      EXPECT_EQ(ea, eb);
    }
  }
  auto reduced = PreprocessToGray8(gray16, Equalization::kGlobalLuma);
  ASSERT_TRUE(reduced.ok());
  EXPECT_GE(DistinctLevels(*reduced), 30);
}

TEST(ImagePreprocessing, GlobalLumaOnColourEqualizesLumaAndKeepsChroma) {
  cv::Mat colour;
  testing::TexturedImage(160, 120, 5).convertTo(colour, CV_8UC3, 0.3, 70);
  auto equalized = EqualizeImage(colour, Equalization::kGlobalLuma);
  ASSERT_TRUE(equalized.ok()) << equalized.status().ToString();
  ASSERT_EQ(equalized->type(), CV_8UC3);
  cv::Mat in_ycrcb;
  cv::Mat out_ycrcb;
  cv::cvtColor(colour, in_ycrcb, cv::COLOR_BGR2YCrCb);
  cv::cvtColor(*equalized, out_ycrcb, cv::COLOR_BGR2YCrCb);
  std::vector<cv::Mat> in_planes;
  std::vector<cv::Mat> out_planes;
  cv::split(in_ycrcb, in_planes);
  cv::split(out_ycrcb, out_planes);
  cv::Mat expected_y;
  cv::equalizeHist(in_planes[0], expected_y);
  // BGR quantization of the round trip costs a few levels, no more.
  cv::Mat diff;
  cv::absdiff(out_planes[0], expected_y, diff);
  EXPECT_LE(cv::mean(diff)[0], 2.0);
  // Chroma moves only by rounding (and clipping of saturated colours).
  cv::absdiff(out_planes[1], in_planes[1], diff);
  EXPECT_LE(cv::mean(diff)[0], 3.0);
  cv::absdiff(out_planes[2], in_planes[2], diff);
  EXPECT_LE(cv::mean(diff)[0], 3.0);
  // The contrast grew.
  cv::Scalar in_mean;
  cv::Scalar in_std;
  cv::Scalar out_mean;
  cv::Scalar out_std;
  cv::meanStdDev(in_planes[0], in_mean, in_std);
  cv::meanStdDev(out_planes[0], out_mean, out_std);
  EXPECT_GT(out_std[0], 2.0 * in_std[0]);
}

TEST(ImagePreprocessing, Colour16AndBgraKeepTypeAndAlpha) {
  cv::Mat colour16;
  testing::TexturedImage(96, 64, 9).convertTo(colour16, CV_16UC3, 100.0, 1000);
  auto eq16 = EqualizeImage(colour16, Equalization::kGlobalLuma);
  ASSERT_TRUE(eq16.ok()) << eq16.status().ToString();
  EXPECT_EQ(eq16->type(), CV_16UC3);
  EXPECT_GT(cv::norm(*eq16, colour16, cv::NORM_INF), 0.0);
  auto clahe16 = EqualizeImage(colour16, Equalization::kClahe);
  ASSERT_TRUE(clahe16.ok()) << clahe16.status().ToString();
  EXPECT_EQ(clahe16->type(), CV_16UC3);

  cv::Mat bgra;
  cv::cvtColor(testing::TexturedImage(96, 64, 10), bgra, cv::COLOR_BGR2BGRA);
  for (int y = 0; y < bgra.rows; ++y) bgra.at<cv::Vec4b>(y, 7)[3] = static_cast<uint8_t>(y);
  auto eq = EqualizeImage(bgra, Equalization::kGlobalLuma);
  ASSERT_TRUE(eq.ok());
  ASSERT_EQ(eq->type(), CV_8UC4);
  for (int y = 0; y < bgra.rows; ++y) {
    EXPECT_EQ(eq->at<cv::Vec4b>(y, 7)[3], bgra.at<cv::Vec4b>(y, 7)[3]);
  }
}

TEST(ImagePreprocessing, ClaheRaisesLocalContrastOnGray8And16) {
  const cv::Mat gray8 = LowContrastGray8();
  ClaheParams clahe;
  clahe.clip_limit = 4.0;
  clahe.tile_cols = 4;
  clahe.tile_rows = 3;
  auto out8 = EqualizeImage(gray8, Equalization::kClahe, clahe);
  ASSERT_TRUE(out8.ok());
  cv::Mat reference;
  cv::createCLAHE(4.0, cv::Size(4, 3))->apply(gray8, reference);
  EXPECT_EQ(cv::norm(*out8, reference, cv::NORM_INF), 0.0);
  EXPECT_GT(DistinctLevels(*out8), DistinctLevels(gray8));

  cv::Mat gray16;
  gray8.convertTo(gray16, CV_16U, 200.0);
  auto out16 = EqualizeImage(gray16, Equalization::kClahe, clahe);
  ASSERT_TRUE(out16.ok());
  EXPECT_EQ(out16->type(), CV_16UC1);
  cv::Scalar in_mean;
  cv::Scalar in_std;
  cv::Scalar out_mean;
  cv::Scalar out_std;
  cv::meanStdDev(gray16, in_mean, in_std);
  cv::meanStdDev(*out16, out_mean, out_std);
  EXPECT_GT(out_std[0], in_std[0]);
}

TEST(ImagePreprocessing, NoneReturnsAnEqualCopy) {
  const cv::Mat gray = LowContrastGray8();
  auto out = EqualizeImage(gray, Equalization::kNone);
  ASSERT_TRUE(out.ok());
  EXPECT_EQ(cv::norm(*out, gray, cv::NORM_INF), 0.0);
  EXPECT_NE(out->data, gray.data);
}

TEST(ImagePreprocessing, ToGray8ScalesSixteenBitAndConvertsColour) {
  cv::Mat gray16(2, 3, CV_16UC1);
  const uint16_t values[6] = {0, 257, 514, 65535, 128, 129};
  for (int i = 0; i < 6; ++i) gray16.at<uint16_t>(i / 3, i % 3) = values[i];
  auto gray8 = ToGray8(gray16);
  ASSERT_TRUE(gray8.ok());
  EXPECT_EQ(gray8->type(), CV_8UC1);
  EXPECT_EQ(gray8->at<uint8_t>(0, 0), 0);
  EXPECT_EQ(gray8->at<uint8_t>(0, 1), 1);
  EXPECT_EQ(gray8->at<uint8_t>(0, 2), 2);
  EXPECT_EQ(gray8->at<uint8_t>(1, 0), 255);
  EXPECT_EQ(gray8->at<uint8_t>(1, 1), 0);  // 128 / 257 rounds down.
  EXPECT_EQ(gray8->at<uint8_t>(1, 2), 1);  // 129 / 257 rounds up.

  const cv::Mat colour = testing::TexturedImage(40, 30, 1);
  auto g = ToGray8(colour);
  ASSERT_TRUE(g.ok());
  cv::Mat reference;
  cv::cvtColor(colour, reference, cv::COLOR_BGR2GRAY);
  EXPECT_EQ(cv::norm(*g, reference, cv::NORM_INF), 0.0);
}

TEST(ImagePreprocessing, RejectsUnsupportedImages) {
  EXPECT_EQ(ToGray8(cv::Mat()).status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(ToGray8(cv::Mat(4, 4, CV_32FC1, cv::Scalar(0))).status().message().find("depth"),
            std::string::npos);
  EXPECT_NE(EqualizeImage(cv::Mat(4, 4, CV_8UC2, cv::Scalar(0)), Equalization::kGlobalLuma)
                .status()
                .message()
                .find("channels"),
            std::string::npos);
  ClaheParams bad;
  bad.tile_cols = 0;
  EXPECT_EQ(EqualizeImage(LowContrastGray8(), Equalization::kClahe, bad).status().code(),
            StatusCode::kInvalidArgument);
}

TEST(ImagePreprocessing, NamesRoundTrip) {
  for (Equalization e : {Equalization::kNone, Equalization::kGlobalLuma, Equalization::kClahe}) {
    auto parsed = EqualizationFromName(EqualizationName(e));
    ASSERT_TRUE(parsed.ok());
    EXPECT_EQ(*parsed, e);
  }
  EXPECT_FALSE(EqualizationFromName("histeq").ok());
}

}  // namespace
}  // namespace helimap::features
