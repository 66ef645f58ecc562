// Conversions between this library's in-memory features and COLMAP's / the map package's forms.
//
// Pixel convention: cv::KeyPoint uses OpenCV's (centre of the top-left pixel at (0, 0)); COLMAP
// files, database.db and map packages use COLMAP's ((0.5, 0.5)). ToColmapPixel adds 0.5,
// FromColmapPixel subtracts it (docs/coordinate_frames.md).
//
// Keypoint shape: COLMAP stores an affine frame (a11, a12, a21, a22) per keypoint; for a keypoint
// of scale s and orientation theta (radians) it is [s cos, -s sin; s sin, s cos] (COLMAP's
// FeatureKeypoint(x, y, scale, orientation)). Here s = cv::KeyPoint::size / 2 (OpenCV's size is a
// diameter, SIFT's size is 2 * sigma) and theta = angle in degrees * pi / 180; an unoriented
// keypoint (angle -1) gets theta = 0, so the round trip returns angle 0 for it.
//
// Descriptors: COLMAP's database.db keeps uint8 rows of 128 columns, obtained from unit-normalized
// float SIFT vectors as min(255, round(512 * v)) (COLMAP FeatureDescriptorsToUnsignedByte).
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "base/status.h"
#include "features/feature_extractor.h"

namespace helimap::features {

// One keypoint as COLMAP stores it (database.db `keypoints` rows of 6 float32 columns).
struct ColmapKeypoint {
  float x = 0.0f;  // COLMAP pixel convention (top-left pixel centre at 0.5).
  float y = 0.0f;
  float a11 = 1.0f;  // Affine shape, pixels.
  float a12 = 0.0f;
  float a21 = 0.0f;
  float a22 = 1.0f;
};

// OpenCV pixel -> COLMAP pixel (+0.5) and back (-0.5).
cv::Point2f ToColmapPixel(const cv::Point2f& opencv_pixel);
cv::Point2f FromColmapPixel(const cv::Point2f& colmap_pixel);

// Keypoints -> COLMAP form (position +0.5, affine shape from size and angle; see header comment).
std::vector<ColmapKeypoint> ToColmapKeypoints(const std::vector<cv::KeyPoint>& keypoints);

// COLMAP form -> keypoints (position -0.5, size = 2 * scale, angle in [0, 360) degrees; response,
// octave and class_id are 0, 0 and -1: COLMAP does not keep them).
std::vector<cv::KeyPoint> FromColmapKeypoints(const std::vector<ColmapKeypoint>& keypoints);

// Descriptors -> COLMAP's uint8 N x 128 form. Accepts 128-column float32 descriptors with
// non-negative elements (SIFT, RootSIFT: each row is L2-normalized, then min(255, round(512 v)))
// and 128-column uint8 ones (copied). Returns Unsupported for other shapes (SURF's 64 floats of
// either sign, binary descriptors): COLMAP's SIFT matcher cannot use them, so they are matched by
// this library and only matches are imported.
Expected<cv::Mat> ToColmapDescriptors(const cv::Mat& descriptors, DescriptorType type);

}  // namespace helimap::features
