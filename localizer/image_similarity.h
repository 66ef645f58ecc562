// Image similarity between a rover query and the map images (the rover paper, Sec. 3).
//
// Matched query keypoints are grouped by the map image their landmark was observed in (the
// package's keypoint -> image links). For each map image a_j with enough correspondences a 2-D
// transform T (homography, or affine for near-planar ground seen from above) from the map image's
// pixels to the query's pixels is fitted with RANSAC and the outliers are dropped. A map image with
// fewer than `min_inliers` inliers (20 in the paper) is a weak match and scores 0. Otherwise its
// inliers F_j (map pixels) are transformed, F'_j = T F_j, and compared with the query inliers G_j
// by the average Hausdorff distance (Eq. 1)
//
//   h_a(F'_j, G_j) = (1 / |F'_j|) sum_{f' in F'_j} min_{g in G_j} ||f' - g||,
//
// scored s(z, a_j) = 1 / (1 + h_a) (Eq. 2) and normalized over all map images into
// p(z | x_j) = s(z, a_j) / sum_i s(z, a_i) (Eq. 3), a distribution over the map images' camera
// locations.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace localizer {

// One putative match: a query keypoint and the map image keypoint its landmark was observed as.
// Pixels are in one convention for both images (the in-memory OpenCV one: centre of the top-left
// pixel at (0, 0)); the score does not depend on which, as long as it is the same.
struct Correspondence {
  cv::Point2f query_px;       // In the query image (or its bird's-eye warp).
  cv::Point2f map_px;         // In map image `map_image_id`.
  uint32_t map_image_id = 0;  // Package image id.
  uint32_t landmark_id = 0;   // Package landmark id (for PnP); not used by the score.
  int query_index = -1;       // Index of the query keypoint, for bookkeeping.
};

// How one map image scored against the query.
struct ImageScore {
  uint32_t map_image_id = 0;
  int num_correspondences = 0;    // Before RANSAC.
  int num_inliers = 0;            // After RANSAC (0 when RANSAC was not run or failed).
  bool weak = true;               // Fewer than min_inliers inliers, or no valid transform.
  double hausdorff_avg_px = 0.0;  // h_a (Eq. 1), query pixels; meaningful when !weak.
  double score = 0.0;             // s (Eq. 2 or Options::score); 0 when weak.
  double probability = 0.0;       // p(z | x_j) (Eq. 3); 0 when weak.
  cv::Matx33d query_from_map = cv::Matx33d::eye();  // T, map pixels -> query pixels.
  std::vector<int> inlier_indices;                  // Indices into the input correspondence vector.
};

// The score of a query against every map image it has correspondences with.
struct SimilarityResult {
  std::vector<ImageScore> images;  // Sorted by probability, descending (weak ones last).
  int num_strong = 0;              // Map images that passed weak-match rejection.
  bool localized() const { return num_strong > 0; }
};

class ImageSimilarityScorer {
 public:
  enum class TransformModel {
    kHomography,  // 8 DoF: any view of a plane (an oblique rover view against a nadir image).
    kAffine,      // 6 DoF: near-planar ground seen from above (after a bird's-eye warp).
  };

  // The score s(z, a_j) of a strong map image.
  enum class Score {
    kHausdorff,  // The paper's s = 1 / (1 + h_a) (Eq. 2). h_a is averaged over RANSAC inliers, so
                 // it is bounded by the RANSAC threshold and separates map images little.
    kInliers,    // s = n_inliers / (1 + h_a): grows with the evidence (the inlier count); an image
                 // seeing the query's whole view outweighs one sharing a corner with it.
  };

  struct Options {
    TransformModel model = TransformModel::kHomography;  // The transform T fitted per map image.
    Score score = Score::kHausdorff;                     // s(z, a_j), see Score.
    double ransac_threshold_px = 6.0;                    // RANSAC inlier distance, query pixels.
    int ransac_max_iterations = 2000;                    // RANSAC iterations per map image.
    double ransac_confidence = 0.995;                    // RANSAC confidence, in (0, 1).
    int min_inliers = 20;           // Weak-match rejection: fewer inliers score 0 (paper: 20).
    bool reject_mirrored = true;    // Transforms with a negative determinant are not a view of
                                    // the ground from above: weak.
    double max_scale_ratio = 50.0;  // |det| of T's linear part outside [1/r^2, r^2]: weak.

    // Returns OK or InvalidArgument naming the first bad field.
    Status Check() const;
  };

  explicit ImageSimilarityScorer(const Options& options);

  // Scores every map image that appears in `correspondences`. Deterministic. Thread-safe.
  SimilarityResult Score(const std::vector<Correspondence>& correspondences) const;

  const Options& options() const { return options_; }

 private:
  Options options_;
};

// Eq. 1: the mean over `from` of the distance to the nearest point of `to`; 0 when `from` is
// empty, +inf when only `to` is empty.
double AverageHausdorffDistance(const std::vector<cv::Point2d>& from,
                                const std::vector<cv::Point2d>& to);

// RANSAC iterations that find, with probability `confidence`, an all-inlier minimal sample of
// `sample_size` points among `num_points` correspondences of which `min_inliers` are inliers:
// ceil(log(1 - confidence) / log(1 - (min_inliers / num_points)^sample_size)), clamped to
// [1, max_iterations]. Score() passes it as RANSAC's iteration limit: only a transform with at
// least min_inliers inliers can pass weak-match rejection, and once RANSAC has found one its own
// adaptive stop needs no more iterations than this, so the limit only cuts the search for images
// that are weak anyway (a map image with 30 correspondences needs 25 iterations instead of up to
// ransac_max_iterations).
int RansacIterationsForMinInliers(int num_points, int min_inliers, int sample_size,
                                  double confidence, int max_iterations);

}  // namespace localizer
}  // namespace helimap
