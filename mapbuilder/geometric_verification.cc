#include "mapbuilder/geometric_verification.h"

#include <opencv2/calib3d.hpp>

namespace helimap {
namespace mapbuilder {

Status VerificationOptions::Check() const {
  if (!(max_error_px > 0.0)) {
    return Status::InvalidArgument("VerificationOptions.max_error_px must be positive");
  }
  if (!(confidence > 0.0 && confidence < 1.0)) {
    return Status::InvalidArgument("VerificationOptions.confidence must be in (0, 1)");
  }
  if (max_iterations < 1) {
    return Status::InvalidArgument("VerificationOptions.max_iterations must be >= 1");
  }
  if (min_num_inliers < 8) {
    return Status::InvalidArgument("VerificationOptions.min_num_inliers must be >= 8");
  }
  if (!(min_inlier_ratio >= 0.0 && min_inlier_ratio <= 1.0)) {
    return Status::InvalidArgument("VerificationOptions.min_inlier_ratio must be in [0, 1]");
  }
  if (!(max_h_inlier_ratio > 0.0 && max_h_inlier_ratio <= 1.0)) {
    return Status::InvalidArgument("VerificationOptions.max_h_inlier_ratio must be in (0, 1]");
  }
  return Status::Ok();
}

namespace {
std::array<double, 9> ToArray(const cv::Mat& m) {
  std::array<double, 9> a = {};
  if (m.rows != 3 || m.cols != 3) return a;
  cv::Mat d;
  m.convertTo(d, CV_64F);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) a[static_cast<size_t>(r * 3 + c)] = d.at<double>(r, c);
  }
  return a;
}
}  // namespace

VerifiedPair VerifyPair(const std::vector<cv::Point2f>& points1,
                        const std::vector<cv::Point2f>& points2,
                        const std::vector<std::pair<int, int>>& matches, const cv::Mat& k1,
                        const cv::Mat& k2, const VerificationOptions& options) {
  VerifiedPair out;
  const int n = static_cast<int>(matches.size());
  if (n < options.min_num_inliers || n < 8) return out;
  std::vector<cv::Point2f> a, b;
  a.reserve(matches.size());
  b.reserve(matches.size());
  for (const auto& [i, j] : matches) {
    if (i < 0 || j < 0 || i >= static_cast<int>(points1.size()) ||
        j >= static_cast<int>(points2.size())) {
      return out;
    }
    a.push_back(points1[static_cast<size_t>(i)]);
    b.push_back(points2[static_cast<size_t>(j)]);
  }
  cv::Mat f_mask, h_mask;
  cv::Mat f;
  try {
    f = cv::findFundamentalMat(a, b, cv::FM_RANSAC, options.max_error_px, options.confidence,
                               options.max_iterations, f_mask);
  } catch (const cv::Exception&) {
    return out;
  }
  if (f.empty() || f.rows != 3) return out;
  int num_f = cv::countNonZero(f_mask);
  if (num_f < options.min_num_inliers ||
      num_f < options.min_inlier_ratio * static_cast<double>(n)) {
    return out;
  }
  cv::Mat h;
  try {
    h = cv::findHomography(a, b, cv::RANSAC, options.max_error_px, h_mask, options.max_iterations,
                           options.confidence);
  } catch (const cv::Exception&) {
    h.release();
  }
  out.num_h_inliers = h.empty() ? 0 : cv::countNonZero(h_mask);
  out.F = ToArray(f);
  out.H = ToArray(h);
  const bool calibrated = !k1.empty() && !k2.empty();
  if (calibrated) {
    cv::Mat e = k2.t() * f * k1;
    out.E = ToArray(e);
  }
  // As COLMAP's two-view estimator: where the homography explains (almost) as many matches as F,
  // the scene is planar for this pair and the pair's inliers are the homography's. Over flat
  // ground the F inlier set also admits matches that slide along the epipolar lines.
  const bool planar = out.num_h_inliers >= options.max_h_inlier_ratio * static_cast<double>(num_f);
  const cv::Mat& mask = planar ? h_mask : f_mask;
  for (int m = 0; m < n; ++m) {
    if (mask.at<uchar>(m)) out.inliers.push_back(matches[static_cast<size_t>(m)]);
  }
  if (planar) {
    out.config = VerifiedConfig::kPlanar;
  } else {
    out.config = calibrated ? VerifiedConfig::kCalibrated : VerifiedConfig::kUncalibrated;
  }
  return out;
}

}  // namespace mapbuilder
}  // namespace helimap
