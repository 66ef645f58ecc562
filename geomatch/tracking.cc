#include "geomatch/tracking.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "features/image_preprocessing.h"

namespace helimap::geomatch {
namespace {

Status OutOfRange(const std::string& field, const std::string& want, double got) {
  std::ostringstream os;
  os << "TrackerOptions." << field << " must be " << want << " (got " << got << ")";
  return Status::InvalidArgument(os.str());
}

FrameResult Fail(FrameResult r, TrackFailure failure, const std::string& message) {
  r.success = false;
  r.failure = failure;
  r.message = message;
  return r;
}

}  // namespace

std::vector<cv::DMatch> VoteOrientationScale(const std::vector<cv::KeyPoint>& query,
                                             const std::vector<cv::KeyPoint>& train,
                                             const std::vector<cv::DMatch>& matches,
                                             double angle_bin_deg, double log2_scale_bin) {
  if (matches.empty()) return {};
  const int angle_bins = std::max(1, static_cast<int>(std::lround(360.0 / angle_bin_deg)));
  // Bin coordinates of every match; upright keypoints (angle < 0) vote for rotation 0.
  std::vector<std::pair<int, int>> bins(matches.size());
  std::map<std::pair<int, int>, int> votes;
  for (size_t i = 0; i < matches.size(); ++i) {
    const cv::KeyPoint& q = query[matches[i].queryIdx];
    const cv::KeyPoint& t = train[matches[i].trainIdx];
    double d_angle = (q.angle >= 0 && t.angle >= 0) ? t.angle - q.angle : 0.0;
    d_angle = std::fmod(std::fmod(d_angle, 360.0) + 360.0, 360.0);
    const int a = static_cast<int>(std::floor(d_angle / (360.0 / angle_bins))) % angle_bins;
    const double ratio = (q.size > 0 && t.size > 0) ? std::log2(t.size / q.size) : 0.0;
    const int s = static_cast<int>(std::floor(ratio / log2_scale_bin));
    bins[i] = {a, s};
    ++votes[bins[i]];
  }
  // The peak of the 3x3-summed histogram (so that a cluster split by a bin edge still wins);
  // ties go to the smallest bin, so the result is deterministic.
  auto neighbourhood = [&](const std::pair<int, int>& b) {
    int sum = 0;
    for (int da = -1; da <= 1; ++da) {
      for (int ds = -1; ds <= 1; ++ds) {
        auto it =
            votes.find({((b.first + da) % angle_bins + angle_bins) % angle_bins, b.second + ds});
        if (it != votes.end()) sum += it->second;
      }
    }
    return sum;
  };
  std::pair<int, int> best = votes.begin()->first;
  int best_sum = -1;
  for (const auto& [b, count] : votes) {
    const int sum = neighbourhood(b);
    if (sum > best_sum) {
      best_sum = sum;
      best = b;
    }
  }
  std::vector<cv::DMatch> kept;
  for (size_t i = 0; i < matches.size(); ++i) {
    int da = std::abs(bins[i].first - best.first);
    da = std::min(da, angle_bins - da);
    if (da <= 1 && std::abs(bins[i].second - best.second) <= 1) kept.push_back(matches[i]);
  }
  return kept;
}

const char* MatchFilterName(MatchFilter filter) {
  return filter == MatchFilter::kRatio ? "ratio" : "min_distance";
}

Expected<MatchFilter> MatchFilterFromName(const std::string& name) {
  if (name == "min_distance") return MatchFilter::kMinDistance;
  if (name == "ratio") return MatchFilter::kRatio;
  return Status::InvalidArgument("match filter must be min_distance|ratio, got '" + name + "'");
}

const char* TrackFailureName(TrackFailure failure) {
  switch (failure) {
    case TrackFailure::kNone:
      return "none";
    case TrackFailure::kBadImage:
      return "bad_image";
    case TrackFailure::kTooFewFeatures:
      return "too_few_features";
    case TrackFailure::kTooFewMatches:
      return "too_few_matches";
    case TrackFailure::kNoHomography:
      return "no_homography";
    case TrackFailure::kTooFewInliers:
      return "too_few_inliers";
    case TrackFailure::kDegenerateHomography:
      return "degenerate_homography";
    case TrackFailure::kOutsideMap:
      return "outside_map";
  }
  return "unknown";
}

Status TrackerOptions::Check() const {
  if (detector != features::FeatureType::kSurf && detector != features::FeatureType::kSift) {
    return Status::InvalidArgument("TrackerOptions.detector must be surf or sift");
  }
  if (!(hessian_threshold >= 0.0))
    return OutOfRange("hessian_threshold", ">= 0", hessian_threshold);
  if (min_features < 0) return OutOfRange("min_features", ">= 0", min_features);
  if (!(map_scale >= 0.25 && map_scale <= 8.0)) {
    return OutOfRange("map_scale", "in [0.25, 8]", map_scale);
  }
  if (!(frame_scale >= 0.1 && frame_scale <= 4.0)) {
    return OutOfRange("frame_scale", "in [0.1, 4]", frame_scale);
  }
  if (max_map_features < 0) return OutOfRange("max_map_features", ">= 0", max_map_features);
  if (max_frame_features < 0) return OutOfRange("max_frame_features", ">= 0", max_frame_features);
  if (!(min_distance_factor >= 1.0)) {
    return OutOfRange("min_distance_factor", ">= 1", min_distance_factor);
  }
  if (!(min_distance_floor >= 0.0)) {
    return OutOfRange("min_distance_floor", ">= 0", min_distance_floor);
  }
  if (!(ratio > 0.0 && ratio <= 1.0)) return OutOfRange("ratio", "in (0, 1]", ratio);
  if (!(vote_angle_bin_deg > 0.0 && vote_angle_bin_deg <= 180.0)) {
    return OutOfRange("vote_angle_bin_deg", "in (0, 180]", vote_angle_bin_deg);
  }
  if (!(vote_log2_scale_bin > 0.0)) {
    return OutOfRange("vote_log2_scale_bin", "> 0", vote_log2_scale_bin);
  }
  if (kdtree_trees < 1 || kdtree_trees > 64) {
    return OutOfRange("kdtree_trees", "in 1..64", kdtree_trees);
  }
  if (kdtree_checks < 1) return OutOfRange("kdtree_checks", ">= 1", kdtree_checks);
  if (!(ransac_threshold_px > 0.0) || !std::isfinite(ransac_threshold_px)) {
    return OutOfRange("ransac_threshold_px", "> 0", ransac_threshold_px);
  }
  if (ransac_max_iterations < 10) {
    return OutOfRange("ransac_max_iterations", ">= 10", ransac_max_iterations);
  }
  if (!(ransac_confidence > 0.0 && ransac_confidence < 1.0)) {
    return OutOfRange("ransac_confidence", "in (0, 1)", ransac_confidence);
  }
  if (min_matches < 4) return OutOfRange("min_matches", ">= 4", min_matches);
  if (min_inliers < 4) return OutOfRange("min_inliers", ">= 4", min_inliers);
  if (!(max_anisotropy >= 1.0)) return OutOfRange("max_anisotropy", ">= 1", max_anisotropy);
  return Status::Ok();
}

bool ApplyHomography(const cv::Matx33d& h, const cv::Point2d& p, cv::Point2d* out) {
  const double w = h(2, 0) * p.x + h(2, 1) * p.y + h(2, 2);
  if (!(w > 1e-12)) return false;
  out->x = (h(0, 0) * p.x + h(0, 1) * p.y + h(0, 2)) / w;
  out->y = (h(1, 0) * p.x + h(1, 1) * p.y + h(1, 2)) / w;
  return std::isfinite(out->x) && std::isfinite(out->y);
}

features::FeatureExtractor::Options MapImageTracker::ExtractorOptions(int max_features) const {
  features::FeatureExtractor::Options o;
  o.type = options_.detector;
  o.equalization =
      options_.equalize ? features::Equalization::kGlobalLuma : features::Equalization::kNone;
  o.surf.hessian_threshold = options_.hessian_threshold;
  o.min_features = options_.min_features;
  o.surf.extended = options_.extended_surf;
  o.max_features = max_features;
  return o;
}

Expected<MapImageTracker> MapImageTracker::Create(const cv::Mat& map_image,
                                                  const TrackerOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_RETURN_IF_ERROR(features::CheckSupportedImage(map_image).WithContext("map image"));
  MapImageTracker tracker;
  tracker.options_ = options;
  tracker.map_size_ = map_image.size();
  const features::FeatureExtractor extractor(tracker.ExtractorOptions(options.max_map_features));
  cv::Mat scaled = map_image;
  if (options.map_scale != 1.0) {
    cv::resize(map_image, scaled, cv::Size(), options.map_scale, options.map_scale,
               options.map_scale > 1.0 ? cv::INTER_CUBIC : cv::INTER_AREA);
  }
  HELIMAP_ASSIGN_OR_RETURN(features::ImageFeatures f, extractor.Extract(scaled));
  if (f.keypoints.size() < 4) {
    return Status::FailedPrecondition(
        "map image: only " + std::to_string(f.keypoints.size()) +
        " features; lower the Hessian threshold or use a more textured map image");
  }
  tracker.map_keypoints_.reserve(f.keypoints.size());
  for (const cv::KeyPoint& k : f.keypoints) {
    // Back to original map pixels: COLMAP u = (u_scaled_opencv + 0.5) / scale.
    cv::KeyPoint shifted = k;
    const float inv = static_cast<float>(1.0 / options.map_scale);
    shifted.pt = (k.pt + cv::Point2f(0.5f, 0.5f)) * inv;
    shifted.size = k.size * inv;
    tracker.map_keypoints_.push_back(shifted);
  }
  tracker.map_descriptors_ = f.descriptors;
  features::MatcherOptions mo;
  mo.algorithm = features::MatchAlgorithm::kFlannKdTree;
  mo.num_trees = options.kdtree_trees;
  mo.checks = options.kdtree_checks;
  mo.seed = options.seed;
  if (options.filter == MatchFilter::kRatio) {
    mo.ratio_test = true;
    mo.ratio = options.ratio;
    mo.min_distance_factor = 0.0;
  } else {
    mo.ratio_test = false;
    mo.min_distance_factor = options.min_distance_factor;
    mo.min_distance_floor = options.min_distance_floor;
  }
  HELIMAP_ASSIGN_OR_RETURN(features::Matcher matcher,
                           features::Matcher::Build(f.descriptors, f.info.type, mo));
  tracker.matcher_ = std::make_shared<features::Matcher>(std::move(matcher));
  return tracker;
}

FrameResult MapImageTracker::Track(const cv::Mat& frame, int frame_index, const std::string& name,
                                   double time_s) const {
  FrameResult r;
  r.frame_index = frame_index;
  r.name = name;
  r.time_s = time_s;
  if (Status s = features::CheckSupportedImage(frame); !s.ok()) {
    return Fail(r, TrackFailure::kBadImage, s.message());
  }
  try {
    const features::FeatureExtractor extractor(ExtractorOptions(options_.max_frame_features));
    cv::Mat scaled = frame;
    if (options_.frame_scale != 1.0) {
      cv::resize(frame, scaled, cv::Size(), options_.frame_scale, options_.frame_scale,
                 options_.frame_scale > 1.0 ? cv::INTER_CUBIC : cv::INTER_AREA);
    }
    Expected<features::ImageFeatures> f = extractor.Extract(scaled);
    if (!f.ok()) return Fail(r, TrackFailure::kBadImage, f.status().message());
    r.num_frame_features = static_cast<int>(f->keypoints.size());
    if (r.num_frame_features < options_.min_matches) {
      return Fail(r, TrackFailure::kTooFewFeatures,
                  std::to_string(r.num_frame_features) + " features on the frame");
    }
    Expected<std::vector<cv::DMatch>> matches = matcher_->Match(f->descriptors);
    if (!matches.ok()) return Fail(r, TrackFailure::kBadImage, matches.status().message());
    r.num_matches = static_cast<int>(matches->size());
    if (r.num_matches < options_.min_matches) {
      return Fail(r, TrackFailure::kTooFewMatches,
                  std::to_string(r.num_matches) + " matches after the filter");
    }
    std::vector<cv::DMatch> kept = *matches;
    if (options_.orientation_scale_vote) {
      kept = VoteOrientationScale(f->keypoints, map_keypoints_, *matches,
                                  options_.vote_angle_bin_deg, options_.vote_log2_scale_bin);
    }
    r.num_voted = static_cast<int>(kept.size());
    if (r.num_voted < options_.min_matches) {
      return Fail(r, TrackFailure::kTooFewMatches,
                  std::to_string(r.num_voted) + " matches after the orientation/scale vote");
    }
    std::vector<cv::Point2f> src, dst;
    src.reserve(kept.size());
    dst.reserve(kept.size());
    for (const cv::DMatch& m : kept) {
      const cv::Point2f& p = f->keypoints[m.queryIdx].pt;
      const float inv = static_cast<float>(1.0 / options_.frame_scale);
      src.emplace_back((p.x + 0.5f) * inv, (p.y + 0.5f) * inv);
      dst.push_back(map_keypoints_[m.trainIdx].pt);
    }
    // OpenCV's RANSAC draws samples with its own fixed-seed RNG: deterministic per call.
    cv::Mat inlier_mask;
    const cv::Mat h =
        cv::findHomography(src, dst, cv::RANSAC, options_.ransac_threshold_px, inlier_mask,
                           options_.ransac_max_iterations, options_.ransac_confidence);
    if (h.empty()) return Fail(r, TrackFailure::kNoHomography, "RANSAC found no homography");
    r.num_inliers = cv::countNonZero(inlier_mask);
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) r.map_from_frame(i, j) = h.at<double>(i, j);
    }
    const cv::Point2d centre(frame.cols / 2.0, frame.rows / 2.0);
    if (!ApplyHomography(r.map_from_frame, centre, &r.position_px)) {
      return Fail(r, TrackFailure::kDegenerateHomography, "the frame centre maps to infinity");
    }
    if (r.num_inliers < options_.min_inliers) {
      return Fail(r, TrackFailure::kTooFewInliers,
                  std::to_string(r.num_inliers) + " RANSAC inliers");
    }
    // Jacobian of the homography at the frame centre: a fold (negative determinant, a mirrored
    // frame) or a strong shear is not a view of flat-ish ground from above.
    const cv::Matx33d& m = r.map_from_frame;
    const double w = m(2, 0) * centre.x + m(2, 1) * centre.y + m(2, 2);
    cv::Matx22d jac;
    for (int i = 0; i < 2; ++i) {
      for (int j = 0; j < 2; ++j) {
        const double p_i = i == 0 ? r.position_px.x : r.position_px.y;
        jac(i, j) = (m(i, j) - p_i * m(2, j)) / w;
      }
    }
    const double det = cv::determinant(jac);
    cv::Mat sv;
    cv::SVD::compute(cv::Mat(jac), sv, cv::SVD::NO_UV);
    const double s_max = sv.at<double>(0), s_min = sv.at<double>(1);
    if (!(det > 0.0) || !(s_min > 1e-9) || s_max / s_min > options_.max_anisotropy) {
      std::ostringstream os;
      os << "homography Jacobian det " << det << ", singular values " << s_max << ", " << s_min;
      return Fail(r, TrackFailure::kDegenerateHomography, os.str());
    }
    if (r.position_px.x < 0.0 || r.position_px.y < 0.0 || r.position_px.x > map_size_.width ||
        r.position_px.y > map_size_.height) {
      return Fail(r, TrackFailure::kOutsideMap, "the frame centre maps outside the map image");
    }
    r.success = true;
    r.failure = TrackFailure::kNone;
    return r;
  } catch (const cv::Exception& e) {
    return Fail(r, TrackFailure::kBadImage, std::string("OpenCV: ") + e.what());
  }
}

}  // namespace helimap::geomatch
