#include "features/colmap_convert.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace helimap::features {

cv::Point2f ToColmapPixel(const cv::Point2f& opencv_pixel) {
  return {opencv_pixel.x + 0.5f, opencv_pixel.y + 0.5f};
}

cv::Point2f FromColmapPixel(const cv::Point2f& colmap_pixel) {
  return {colmap_pixel.x - 0.5f, colmap_pixel.y - 0.5f};
}

std::vector<ColmapKeypoint> ToColmapKeypoints(const std::vector<cv::KeyPoint>& keypoints) {
  std::vector<ColmapKeypoint> out;
  out.reserve(keypoints.size());
  for (const cv::KeyPoint& k : keypoints) {
    const double scale = k.size / 2.0;
    const double theta = k.angle < 0.0f ? 0.0 : k.angle * M_PI / 180.0;
    ColmapKeypoint c;
    const cv::Point2f p = ToColmapPixel(k.pt);
    c.x = p.x;
    c.y = p.y;
    c.a11 = static_cast<float>(scale * std::cos(theta));
    c.a12 = static_cast<float>(-scale * std::sin(theta));
    c.a21 = static_cast<float>(scale * std::sin(theta));
    c.a22 = static_cast<float>(scale * std::cos(theta));
    out.push_back(c);
  }
  return out;
}

std::vector<cv::KeyPoint> FromColmapKeypoints(const std::vector<ColmapKeypoint>& keypoints) {
  std::vector<cv::KeyPoint> out;
  out.reserve(keypoints.size());
  for (const ColmapKeypoint& c : keypoints) {
    const double scale = std::hypot(static_cast<double>(c.a11), static_cast<double>(c.a21));
    double angle =
        std::atan2(static_cast<double>(c.a21), static_cast<double>(c.a11)) * 180.0 / M_PI;
    if (angle < 0.0) angle += 360.0;
    if (angle >= 360.0) angle -= 360.0;
    out.emplace_back(FromColmapPixel(cv::Point2f(c.x, c.y)), static_cast<float>(2.0 * scale),
                     static_cast<float>(angle), 0.0f, 0, -1);
  }
  return out;
}

Expected<cv::Mat> ToColmapDescriptors(const cv::Mat& descriptors, DescriptorType type) {
  if (descriptors.dims != 2 || descriptors.channels() != 1 ||
      descriptors.type() != DescriptorMatType(type)) {
    return Status::InvalidArgument("ToColmapDescriptors: matrix type does not match the " +
                                   std::string(DescriptorTypeName(type)) + " descriptor type");
  }
  if (descriptors.cols != 128 || type == DescriptorType::kBinary) {
    return Status::Unsupported(
        "ToColmapDescriptors: COLMAP keeps 128-column SIFT-like descriptors; " +
        std::string(DescriptorTypeName(type)) + " descriptors with " +
        std::to_string(descriptors.cols) +
        " columns cannot be converted (match them with features::Matcher instead)");
  }
  if (type == DescriptorType::kUint8) return descriptors.clone();
  cv::Mat out(descriptors.rows, 128, CV_8U);
  for (int r = 0; r < descriptors.rows; ++r) {
    const float* in = descriptors.ptr<float>(r);
    double norm_sq = 0.0;
    for (int c = 0; c < 128; ++c) {
      if (!(in[c] >= 0.0f) || !std::isfinite(in[c])) {
        return Status::Unsupported("ToColmapDescriptors: row " + std::to_string(r) +
                                   " has a negative or non-finite element; only non-negative "
                                   "SIFT-like descriptors map to COLMAP's uint8 form");
      }
      norm_sq += static_cast<double>(in[c]) * in[c];
    }
    const double inv = norm_sq > 0.0 ? 1.0 / std::sqrt(norm_sq) : 0.0;
    uint8_t* dst = out.ptr<uint8_t>(r);
    for (int c = 0; c < 128; ++c) {
      const double v = std::min(255.0, std::round(512.0 * in[c] * inv));
      dst[c] = static_cast<uint8_t>(v);
    }
  }
  return out;
}

}  // namespace helimap::features
