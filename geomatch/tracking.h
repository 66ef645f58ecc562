// Tracking a flight on a map image (papers/000, "LAIGDE"): each frame of an aerial video is
// registered on one database image (a satellite or orbital image, the tiler's orthomosaic, or a
// panorama stitched from an earlier flight) by a homography, and the frame centre mapped through
// that homography is the vehicle's position on the map image.
//
// Per frame, following the paper's Algorithm 1:
//   1. contrast equalization of the luminance histogram (YCrCb, Y equalized; section III.A), on or
//      off, applied to the map image and to every frame;
//   2. SURF (features/surf.h) with a Hessian threshold (the paper's minHessian = 6000) on both;
//      SIFT is available as the comparison detector;
//   3. nearest-neighbour matching of frame descriptors against a FLANN kd-tree over the map
//      descriptors (built once per map image);
//   4. the paper's "distance < k * minimum distance" filter (default k = 2, section IV), or Lowe's
//      ratio test as the alternative;
//   5. (optional, on by default) a vote over the matches' relative orientation and scale (the
//      keypoint angle difference and size ratio; Lowe, IJCV 2004, section 7.3): true matches of
//      one frame share one rotation and one scale change, so only the matches in and next to the
//      most popular bin go on; with few map features per footprint this removes most of the
//      outliers that would otherwise let RANSAC accept a chance homography;
//   6. RANSAC homography (cv::findHomography) with a configurable reprojection threshold in
//      map-image pixels (the paper's ransacReprojThreshold, eq. in section IV);
//   7. the frame centre mapped through the homography gives the position on the map image.
// A frame fails (and is reported as failed, never invented) when it has too few features,
// matches or inliers, or when the homography is degenerate (folds, collapses, is implausibly
// anisotropic) or puts the frame centre outside the map image.
//
// Pixel convention: every position and homography in this header uses COLMAP's pixel convention
// (centre of the top-left pixel at (0.5, 0.5)); the OpenCV keypoints of the features library are
// shifted by +0.5 before estimation.
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "features/feature_extractor.h"
#include "features/matcher.h"

namespace helimap::geomatch {

// Which filter selects matches before RANSAC.
enum class MatchFilter {
  kMinDistance,  // The paper's: keep d <= k * (smallest distance over the frame's matches).
  kRatio,        // Lowe's ratio test: keep d1 < ratio * d2.
};

// "min_distance" or "ratio".
const char* MatchFilterName(MatchFilter filter);
// Parses a name written by MatchFilterName(); InvalidArgument otherwise.
Expected<MatchFilter> MatchFilterFromName(const std::string& name);

// Why a frame was not localized.
enum class TrackFailure {
  kNone,                  // Success.
  kBadImage,              // Empty, unreadable or unsupported frame.
  kTooFewFeatures,        // The frame has fewer than min_matches features.
  kTooFewMatches,         // Fewer than min_matches matches survived the filter.
  kNoHomography,          // RANSAC found no model.
  kTooFewInliers,         // The best homography has fewer than min_inliers inliers.
  kDegenerateHomography,  // The homography folds, collapses or distorts beyond the limits.
  kOutsideMap,            // The frame centre maps outside the map image.
};

// "none", "bad_image", "too_few_features", "too_few_matches", "no_homography", "too_few_inliers",
// "degenerate_homography" or "outside_map".
const char* TrackFailureName(TrackFailure failure);

// Configuration of the tracker; every step's parameter is here.
struct TrackerOptions {
  features::FeatureType detector = features::FeatureType::kSurf;  // kSurf (paper) or kSift.
  double hessian_threshold = 6000.0;  // SURF det(H) threshold, OpenCV units; >= 0.
  // Adaptive threshold (features::FeatureExtractor::Options::min_features): a frame or map image
  // giving fewer features at the threshold is re-detected at halved thresholds (down to 1/64) until
  // it has this many, so that feature-poor terrain still tracks; 0 = off (the paper's fixed
  // threshold); >= 0.
  int min_features = 0;
  bool extended_surf = false;  // 128-d SURF descriptors instead of 64-d.
  bool equalize = true;        // Luminance histogram equalization of map and frames.
  // Resampling of the map image before detection (e.g. 2 = twice the size, so that blobs smaller
  // than the 9x9 filter of a coarse orbital image are found); positions are reported in the
  // original map pixels; in [0.25, 8].
  double map_scale = 2.0;
  // Resampling of every frame before detection (e.g. 0.5 brings a frame finer than the map
  // closer to the map's ground sample distance); positions use the original frame; in [0.1, 4].
  double frame_scale = 1.0;
  int max_map_features = 20000;                    // Strongest map-image features kept; 0 = all.
  int max_frame_features = 4000;                   // Strongest frame features kept; 0 = all.
  MatchFilter filter = MatchFilter::kMinDistance;  // Match filter before RANSAC.
  double min_distance_factor = 2.0;                // k of "d <= k * min distance"; >= 1.
  // Lower bound of the min-distance threshold, descriptor distance units (unit-norm SURF/SIFT
  // descriptors); keeps a usable set when the best match is nearly perfect; >= 0.
  double min_distance_floor = 0.25;
  double ratio = 0.8;                  // Ratio-test threshold d1 / d2 (kRatio); in (0, 1].
  bool orientation_scale_vote = true;  // Keep matches consistent with the dominant rotation/scale.
  double vote_angle_bin_deg = 30.0;    // Vote bin width of the rotation, degrees; in (0, 180].
  double vote_log2_scale_bin = 0.5;    // Vote bin width of log2(size ratio); > 0.
  int kdtree_trees = 4;                // FLANN randomized kd-trees; 1..64.
  int kdtree_checks = 128;             // Descriptors compared per query; >= 1.
  double ransac_threshold_px = 3.0;    // RANSAC reprojection threshold, map-image pixels; > 0.
  int ransac_max_iterations = 5000;    // RANSAC iterations; >= 10.
  double ransac_confidence = 0.995;    // RANSAC confidence; in (0, 1).
  int min_matches = 6;                 // Fewer filtered matches fail the frame; >= 4.
  int min_inliers = 8;                 // Fewer RANSAC inliers fail the frame; >= 4.
  // Largest ratio of the singular values of the homography's Jacobian at the frame centre; a
  // larger ratio (strong shear or collapse) is rejected as degenerate; >= 1.
  double max_anisotropy = 3.0;
  uint64_t seed = 0;  // Seed of the kd-tree construction (deterministic results).

  // Returns InvalidArgument naming the first field out of range.
  Status Check() const;
};

// The outcome of tracking one frame.
struct FrameResult {
  int frame_index = 0;   // Position in the sequence (0-based).
  std::string name;      // Image file name, or the frame number for a video.
  double time_s = -1.0;  // Frame time, seconds (video timestamp or -1 when unknown).
  bool success = false;
  TrackFailure failure = TrackFailure::kNone;  // Why it failed (kNone on success).
  std::string message;                         // Human-readable detail of a failure.
  int num_frame_features = 0;                  // Features detected on the frame.
  int num_matches = 0;                         // Matches after the filter.
  int num_voted = 0;                           // Matches after the orientation/scale vote.
  int num_inliers = 0;                         // RANSAC inliers (0 when none).
  // The frame centre (width/2, height/2) on the map image, COLMAP pixels (valid on success, and
  // also filled for kOutsideMap / kDegenerateHomography when a homography exists).
  cv::Point2d position_px{0.0, 0.0};
  // map_pixel ~ map_from_frame * frame_pixel (homogeneous), COLMAP pixels; zero when none.
  cv::Matx33d map_from_frame = cv::Matx33d::zeros();
};

// Registers frames on one map image. Built once per map image (features and kd-tree of the map);
// immutable afterwards. Thread-safe: Track() may be called concurrently.
class MapImageTracker {
 public:
  // Extracts the map image's features and builds the kd-tree. `map_image` is 8/16-bit grey, BGR
  // or BGRA. InvalidArgument for bad options or an unsupported image; FailedPrecondition when the
  // map image yields fewer than 4 features.
  static Expected<MapImageTracker> Create(const cv::Mat& map_image, const TrackerOptions& options);

  // Localizes one frame. Never fails as a call: every failure is a FrameResult with
  // success == false and a reason. `frame_index`, `name` and `time_s` are copied into the result.
  FrameResult Track(const cv::Mat& frame, int frame_index = 0, const std::string& name = "",
                    double time_s = -1.0) const;

  const TrackerOptions& options() const { return options_; }
  // Size of the map image, pixels.
  cv::Size map_size() const { return map_size_; }
  // Number of map-image features in the index.
  int num_map_features() const { return static_cast<int>(map_keypoints_.size()); }

 private:
  MapImageTracker() = default;
  features::FeatureExtractor::Options ExtractorOptions(int max_features) const;

  TrackerOptions options_;
  cv::Size map_size_;
  std::vector<cv::KeyPoint> map_keypoints_;  // COLMAP pixels (pt shifted by +0.5).
  cv::Mat map_descriptors_;
  std::shared_ptr<features::Matcher> matcher_;
};

// The orientation/scale vote of step 5: bins every match by the rotation (train angle - query
// angle, degrees) and log2(train size / query size), finds the 3x3 bin neighbourhood with the most
// votes and returns the matches inside it, in their input order. Upright keypoints (angle -1)
// vote for rotation 0. Exposed for tests.
std::vector<cv::DMatch> VoteOrientationScale(const std::vector<cv::KeyPoint>& query,
                                             const std::vector<cv::KeyPoint>& train,
                                             const std::vector<cv::DMatch>& matches,
                                             double angle_bin_deg, double log2_scale_bin);

// Maps a point through a homography (COLMAP pixels in and out). Returns false when the point maps
// to infinity (w ~ 0) or behind (w < 0).
bool ApplyHomography(const cv::Matx33d& h, const cv::Point2d& p, cv::Point2d* out);

}  // namespace helimap::geomatch
