#include "localizer/image_similarity.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <opencv2/calib3d.hpp>

namespace helimap {
namespace localizer {
namespace {

Status Bad(const std::string& field, const std::string& why) {
  return Status::InvalidArgument("ImageSimilarityScorer::Options." + field + " " + why);
}

cv::Point2d Apply(const cv::Matx33d& t, const cv::Point2f& p) {
  const cv::Vec3d q = t * cv::Vec3d(p.x, p.y, 1.0);
  return {q[0] / q[2], q[1] / q[2]};
}

}  // namespace

Status ImageSimilarityScorer::Options::Check() const {
  if (!(ransac_threshold_px > 0.0)) return Bad("ransac_threshold_px", "must be > 0");
  if (ransac_max_iterations < 1) return Bad("ransac_max_iterations", "must be >= 1");
  if (!(ransac_confidence > 0.0 && ransac_confidence < 1.0)) {
    return Bad("ransac_confidence", "must be in (0, 1)");
  }
  if (min_inliers < 4) return Bad("min_inliers", "must be >= 4 (a homography needs 4 points)");
  if (!(max_scale_ratio >= 1.0)) return Bad("max_scale_ratio", "must be >= 1");
  return Status::Ok();
}

int RansacIterationsForMinInliers(int num_points, int min_inliers, int sample_size,
                                  double confidence, int max_iterations) {
  max_iterations = std::max(1, max_iterations);
  if (num_points <= 0 || min_inliers <= 0 || sample_size <= 0) return max_iterations;
  const double w = std::min(1.0, static_cast<double>(min_inliers) / num_points);
  const double all_inliers = std::pow(w, sample_size);  // P(a sample is all inliers).
  if (all_inliers >= 1.0) return 1;
  const double n = std::log(1.0 - confidence) / std::log(1.0 - all_inliers);
  if (!std::isfinite(n) || n >= max_iterations) return max_iterations;
  return std::max(1, static_cast<int>(std::ceil(n)));
}

ImageSimilarityScorer::ImageSimilarityScorer(const Options& options) : options_(options) {}

double AverageHausdorffDistance(const std::vector<cv::Point2d>& from,
                                const std::vector<cv::Point2d>& to) {
  if (from.empty()) return 0.0;
  if (to.empty()) return std::numeric_limits<double>::infinity();
  // Groups are a few hundred points at most: the quadratic scan is cheaper than building a tree.
  // Squared distances in the scan (std::hypot guards against overflow at ~10x the cost; pixel
  // coordinates cannot overflow), one square root per point.
  double sum = 0.0;
  for (const cv::Point2d& f : from) {
    double best = std::numeric_limits<double>::infinity();
    for (const cv::Point2d& g : to) {
      const double dx = f.x - g.x;
      const double dy = f.y - g.y;
      best = std::min(best, dx * dx + dy * dy);
    }
    sum += std::sqrt(best);
  }
  return sum / static_cast<double>(from.size());
}

SimilarityResult ImageSimilarityScorer::Score(
    const std::vector<Correspondence>& correspondences) const {
  // std::map keeps the groups in image-id order, so the result does not depend on input order
  // beyond RANSAC's own (deterministic) sampling.
  std::map<uint32_t, std::vector<int>> groups;
  for (size_t i = 0; i < correspondences.size(); ++i) {
    groups[correspondences[i].map_image_id].push_back(static_cast<int>(i));
  }
  SimilarityResult result;
  double total = 0.0;
  for (const auto& [image_id, members] : groups) {
    ImageScore s;
    s.map_image_id = image_id;
    s.num_correspondences = static_cast<int>(members.size());
    if (s.num_correspondences >= options_.min_inliers) {
      std::vector<cv::Point2f> map_pts, query_pts;
      for (int i : members) {
        map_pts.push_back(correspondences[i].map_px);
        query_pts.push_back(correspondences[i].query_px);
      }
      std::vector<uchar> mask;
      cv::Mat t;
      const bool homography = options_.model == TransformModel::kHomography;
      const int iterations = RansacIterationsForMinInliers(
          s.num_correspondences, options_.min_inliers, homography ? 4 : 3,
          options_.ransac_confidence, options_.ransac_max_iterations);
      if (homography) {
        // OpenCV's USAC (LO-RANSAC with local optimisation) is ~5x faster here than its classic
        // RANSAC (score step 40 -> 8.5 ms per query on a 435-image map) at the same poses; its
        // sample checks refuse orientation-reversing homographies, so the classic one serves
        // reject_mirrored == false.
        const int method = options_.reject_mirrored ? cv::USAC_FAST : cv::RANSAC;
        t = cv::findHomography(map_pts, query_pts, method, options_.ransac_threshold_px, mask,
                               iterations, options_.ransac_confidence);
      } else {
        cv::Mat a =
            cv::estimateAffine2D(map_pts, query_pts, mask, cv::RANSAC, options_.ransac_threshold_px,
                                 static_cast<size_t>(iterations), options_.ransac_confidence, 10);
        if (!a.empty()) {
          t = cv::Mat::eye(3, 3, CV_64F);
          a.copyTo(t.rowRange(0, 2));
        }
      }
      bool valid = !t.empty() && cv::checkRange(t);
      if (valid) {
        s.query_from_map = cv::Matx33d(t);
        const cv::Matx33d& h = s.query_from_map;
        const double det = (h(0, 0) * h(1, 1) - h(0, 1) * h(1, 0)) / (h(2, 2) * h(2, 2));
        const double r2 = options_.max_scale_ratio * options_.max_scale_ratio;
        if (options_.reject_mirrored && det <= 0.0) valid = false;
        if (std::abs(det) > r2 || std::abs(det) < 1.0 / r2) valid = false;
      }
      if (valid) {
        std::vector<cv::Point2d> transformed, measured;
        for (size_t k = 0; k < members.size(); ++k) {
          if (!mask[k]) continue;
          s.inlier_indices.push_back(members[k]);
          transformed.push_back(Apply(s.query_from_map, map_pts[k]));
          measured.push_back(query_pts[k]);
        }
        s.num_inliers = static_cast<int>(s.inlier_indices.size());
        if (s.num_inliers >= options_.min_inliers) {
          s.weak = false;
          s.hausdorff_avg_px = AverageHausdorffDistance(transformed, measured);  // Eq. 1
          s.score = 1.0 / (1.0 + s.hausdorff_avg_px);                            // Eq. 2
          if (options_.score == Score::kInliers) s.score *= s.num_inliers;
          total += s.score;
          ++result.num_strong;
        }
      }
      if (s.weak) s.inlier_indices.clear();
    }
    result.images.push_back(std::move(s));
  }
  for (ImageScore& s : result.images) {
    s.probability = total > 0.0 ? s.score / total : 0.0;  // Eq. 3
  }
  std::stable_sort(result.images.begin(), result.images.end(),
                   [](const ImageScore& a, const ImageScore& b) {
                     if (a.probability != b.probability) return a.probability > b.probability;
                     return a.num_inliers > b.num_inliers;
                   });
  return result;
}

}  // namespace localizer
}  // namespace helimap
