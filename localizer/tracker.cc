#include "localizer/tracker.h"

namespace helimap {
namespace localizer {

Status RoverTracker::Options::Check() const {
  HELIMAP_RETURN_IF_ERROR(filter.Check());
  HELIMAP_RETURN_IF_ERROR(observation.Check());
  return Status::Ok();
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
  HELIMAP_ASSIGN_OR_RETURN(LocalizationResult r,
                           localizer_->LocalizeImage(image, camera_, nullptr));
  out.localized = r.localized;
  out.num_candidates = static_cast<int>(r.candidates.size());
  out.num_matches = r.num_matches;
  out.timings = r.timings;
  if (r.pnp) out.pnp_inliers = r.pnp->num_inliers;
  out.pnp_pose = r.rover_pose;
  if (r.localized || r.rover_pose) {
    const std::vector<PoseHypothesis> hypotheses =
        options_.use_hypotheses ? MakeHypotheses(r, look_, options_.observation)
                                : std::vector<PoseHypothesis>();
    HELIMAP_RETURN_IF_ERROR(
        filter_.Update(MakeLikelihood(r, look_, options_.observation), hypotheses));
    out.updated = true;
  }
  // Without an update the stored summary predates the prediction; recompute it.
  out.belief = out.updated ? filter_.Summary() : filter_.Summarize();
  return out;
}

}  // namespace localizer
}  // namespace helimap
