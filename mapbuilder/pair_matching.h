// Matching and two-view verification of image pairs, and writing them into COLMAP's database.
//
// Shared by the matching stage (the selected pairs of the whole survey) and the rescue stage (extra
// pairs for the images the mapper left out): one kd-tree index per image that takes part, built
// once and shared by all of its pairs; the ratio test and, optionally, the mutual check; then
// RANSAC verification (geometric_verification.h).
#pragma once

#include <opencv2/core.hpp>
#include <utility>
#include <vector>

#include "base/status.h"
#include "colmap_io/database.h"
#include "features/feature_extractor.h"
#include "features/matcher.h"
#include "mapbuilder/geometric_verification.h"

namespace helimap {
namespace mapbuilder {

// The images that pairs refer to, by database index u (COLMAP image id u + 1).
struct MatchingImages {
  std::vector<features::ImageFeatures> features;  // Per image; keypoints in OpenCV convention.
  std::vector<cv::Mat> calibration;               // Per image, 3x3 K (CV_64F), or empty.
};

// One matched and verified pair (a < b, database indices).
struct MatchedPair {
  int a = 0, b = 0;
  std::vector<std::pair<int, int>> matches;  // Putative matches (keypoint index in a, in b).
  VerifiedPair verified;                     // kDegenerate when verification failed.
};

// Options of MatchAndVerify.
struct PairMatchingOptions {
  features::MatcherOptions matcher;  // Index and search.
  bool mutual_matches = true;        // Keep only mutual nearest neighbours (both directions).
  VerificationOptions verification;  // RANSAC verification.
  int num_threads = 2;               // Workers; the result does not depend on it.
  Status Check() const;
};

// Matches and verifies every pair of `pairs` (indices into images). Errors: an index out of range,
// or an index that cannot be built for an image's descriptors.
Expected<std::vector<MatchedPair>> MatchAndVerify(const MatchingImages& images,
                                                  const std::vector<std::pair<int, int>>& pairs,
                                                  const PairMatchingOptions& options);

// Writes the pairs' matches and verified geometries (COLMAP ids u + 1) in one transaction;
// replaces what the database held for those pairs. Returns the number of verified pairs written.
Expected<long long> WriteMatchedPairs(colmap::Database* db, const std::vector<MatchedPair>& pairs);

// 3x3 calibration matrix of a COLMAP camera model's parameters (single-focal models use f twice).
cv::Mat CalibrationMatrix(const std::string& model, const std::vector<double>& params);

}  // namespace mapbuilder
}  // namespace helimap
