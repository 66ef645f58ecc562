#include "localizer/tracker.h"

#include <algorithm>

namespace helimap {
namespace localizer {

Status RoverTracker::Options::Check() const {
  HELIMAP_RETURN_IF_ERROR(filter.Check());
  HELIMAP_RETURN_IF_ERROR(observation.Check());
  if (!(converged_search_margin_m >= 0.0)) {
    return Status::InvalidArgument("RoverTracker::Options.converged_search_margin_m must be >= 0");
  }
  return Status::Ok();
}

RoverTracker::Options RoverTracker::ScaledToMap(const MapBounds& bounds, Options base) {
  const double d = std::max(bounds.Width(), bounds.Height());
  if (!(d > 0.0)) return base;
  base.filter.mode_cell_m = std::clamp(d / 16.0, 0.25, 1.0);
  base.filter.mode_radius_m = 2.0 * base.filter.mode_cell_m;
  base.observation.sigma_m = std::clamp(d / 16.0, 0.25, 2.0);
  return base;
}

RoverTracker::RoverTracker(const Localizer* localizer, const CameraIntrinsics& camera,
                           const Options& options)
    : localizer_(localizer),
      camera_(camera),
      options_(options),
      filter_(options.filter, localizer->bounds()),
      look_(LookPointInBody(camera, localizer->options().mount,
                            localizer->options().look_max_range_m)) {}

Status RoverTracker::InitializeInRegion(const PriorRegion& region) {
  return filter_.InitializeInRegion(region);
}

Expected<TrackStep> RoverTracker::Step(const OdometryIncrement* odometry, const cv::Mat& image) {
  TrackStep out;
  out.step = steps_++;
  if (odometry != nullptr) filter_.Predict(*odometry);
  // The belief before this frame's update (after the prediction) may narrow the tile search.
  const BeliefSummary& before = filter_.Summary();
  std::optional<PriorRegion> prior;
  if (options_.converged_search_margin_m > 0.0 && before.converged) {
    prior =
        PriorRegion{before.mean.x_m, before.mean.y_m,
                    localizer_->options().look_max_range_m + options_.converged_search_margin_m};
  }
  HELIMAP_ASSIGN_OR_RETURN(LocalizationResult r,
                           localizer_->LocalizeImage(image, camera_, prior ? &*prior : nullptr));
  out.searched_near_belief = prior.has_value();
  out.num_tiles_searched = r.num_tiles_searched;
  if (prior && !r.localized) {
    HELIMAP_ASSIGN_OR_RETURN(r, localizer_->LocalizeImage(image, camera_, nullptr));
    out.num_tiles_searched += r.num_tiles_searched;
  }
  out.localized = r.localized;
  out.num_candidates = static_cast<int>(r.candidates.size());
  out.num_query_features = r.num_query_features;
  out.num_matches = r.num_matches;
  out.timings = r.timings;
  if (r.pnp) out.pnp_inliers = r.pnp->num_inliers;
  out.pnp_pose = r.rover_pose;
  if (r.localized || r.rover_pose) {
    // A metric pose the gate rejects is not offered as a hypothesis either.
    const std::optional<PoseMeasurement> pose = MakePoseMeasurement(r, options_.observation);
    double d2 = 0.0;
    const bool gated = pose && filter_.GatesOut(*pose, &d2);
    const std::vector<PoseHypothesis> hypotheses =
        options_.use_hypotheses ? MakeHypotheses(r, look_, options_.observation, !gated)
                                : std::vector<PoseHypothesis>();
    // Without a strong map image the similarity likelihood would be its constant floor: no
    // evidence, which the filter must not read as an inconsistent observation (with a pose only).
    const bool similarity = r.localized || !pose;
    HELIMAP_RETURN_IF_ERROR(filter_.Update(
        similarity ? MakeLikelihood(r, look_, options_.observation) : LikelihoodFunction(),
        hypotheses, pose ? &*pose : nullptr));
    out.updated = true;
  }
  // Without an update the stored summary predates the prediction; recompute it.
  out.belief = out.updated ? filter_.Summary() : filter_.Summarize();
  return out;
}

}  // namespace localizer
}  // namespace helimap
