// Two-view geometric verification of putative matches, producing what COLMAP's
// two_view_geometries table holds (configuration, inlier matches, F, E, H).
//
// Following COLMAP's TwoViewGeometry::EstimateCalibrated (colmap/estimators/two_view_geometry.cc):
// a fundamental matrix F and a homography H are estimated with RANSAC (OpenCV's
// findFundamentalMat / findHomography); with known intrinsics the essential matrix is
// E = K2^T F K1. The inliers kept are those of F (the epipolar constraint holds for any scene,
// including the relief of rocks and craters that a homography would reject). The configuration
// is kPlanar when H explains nearly as many matches as F (ratio >= max_h_inlier_ratio; a nadir
// view of flat ground), else kCalibrated with intrinsics or kUncalibrated without. Fewer than
// min_num_inliers inliers is kDegenerate with no inliers. The mapper re-estimates the relative
// pose of its initial pair itself; it uses our inlier matches for the correspondence graph.
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <optional>
#include <utility>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace mapbuilder {

struct VerificationOptions {
  double max_error_px = 3.0;        // RANSAC epipolar / transfer error, pixels.
  double confidence = 0.999;        // RANSAC confidence.
  int max_iterations = 5000;        // RANSAC iterations.
  int min_num_inliers = 15;         // Fewer inliers: the pair is rejected (degenerate).
  double min_inlier_ratio = 0.1;    // Fewer than this fraction of matches inliers: rejected.
  double max_h_inlier_ratio = 0.8;  // H/F inlier ratio above which a pair is called planar.
  Status Check() const;
};

// COLMAP configuration codes (same numbers as colmap::TwoViewConfig).
enum class VerifiedConfig : int {
  kDegenerate = 1,
  kCalibrated = 2,
  kUncalibrated = 3,
  kPlanar = 4
};

struct VerifiedPair {
  VerifiedConfig config = VerifiedConfig::kDegenerate;
  std::vector<std::pair<int, int>> inliers;  // (index in image 1, index in image 2).
  int num_h_inliers = 0;
  std::array<double, 9> F = {};  // Row-major, x2^T F x1 = 0.
  std::array<double, 9> E = {};  // Row-major, zeros without intrinsics.
  std::array<double, 9> H = {};  // Row-major, x2 ~ H x1.
};

// Verifies `matches` (index pairs into points1 / points2, pixel positions in any consistent
// convention). `k1`/`k2` are 3x3 calibration matrices (CV_64F) or empty when unknown.
// Never fails on bad geometry: a pair that does not verify comes back kDegenerate.
VerifiedPair VerifyPair(const std::vector<cv::Point2f>& points1,
                        const std::vector<cv::Point2f>& points2,
                        const std::vector<std::pair<int, int>>& matches, const cv::Mat& k1,
                        const cv::Mat& k2, const VerificationOptions& options);

}  // namespace mapbuilder
}  // namespace helimap
