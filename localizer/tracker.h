// The rover's sequence loop: odometry prediction, one image observation, filter update, per step.
//
// RoverTracker glues a Localizer (one image against the map) to a ParticleFilter (the belief) with
// the observation model of localizer.h (MakeLikelihood, MakePoseMeasurement: the metric pose as a
// gated measurement, MakeHypotheses; a pose the filter's gate rejects is not offered as a
// hypothesis either). It is what the
// `localizer sequence` CLI, the end-to-end tests and the benchmark run, and what a rover
// integrator calls once per frame:
//
//   auto loc = Localizer::Open("map.hmap", localizer_options);
//   RoverTracker tracker(&*loc, camera, RoverTracker::Options());
//   for each frame k: auto step = tracker.Step(k == 0 ? nullptr : &odometry[k], image_k);
//                     use step->belief.mean, .covariance, .converged, .confidence
//
// Thread-compatible (one thread at a time); deterministic for a given filter seed.
#pragma once

#include <opencv2/core.hpp>
#include <optional>

#include "base/status.h"
#include "localizer/localizer.h"
#include "localizer/particle_filter.h"

namespace helimap {
namespace localizer {

// What one Step() did.
struct TrackStep {
  int step = 0;                       // 0-based index of this Step() call.
  bool updated = false;               // The filter was updated with the image's observation.
  bool localized = false;             // The image matched at least one map image strongly.
  int num_candidates = 0;             // Strong map images.
  int num_query_features = 0;         // Features detected in the query.
  int num_matches = 0;                // Query -> landmark matches.
  int pnp_inliers = 0;                // 0 when there was no PnP pose.
  int num_tiles_searched = 0;         // Tiles searched for this frame (both queries, if repeated).
  bool searched_near_belief = false;  // The first query was restricted to the converged belief.
  std::optional<Pose2> pnp_pose;      // The PnP rover pose, when there was one.
  BeliefSummary belief;               // The filter's summary after this step.
  LocalizationTimings timings;        // Of the image observation.
};

class RoverTracker {
 public:
  struct Options {
    ParticleFilter::Options filter;       // Particles, motion noise, injection, convergence.
    ObservationModelOptions observation;  // Likelihood and hypotheses from an observation.
    bool use_hypotheses = true;           // Sensor resetting from PnP / candidate poses.
    // Once the belief has converged, search only the tiles within this many metres of its mean
    // plus the look range (LocalizerOptions::look_max_range_m); 0 searches every tile always.
    // A restricted query that matches nothing is repeated over all tiles, so a kidnapped rover
    // still finds its new place. Only tiled packages gain (a one-tile map searches the same).
    double converged_search_margin_m = 3.0;
    Status Check() const;
  };

  // `base` with the length scales of the belief set for a map of `bounds`: with D the larger side
  // of the map in metres, the mode histogram cell is clamp(D / 16, 0.25, 1) m, the mode radius
  // twice the cell, and the observation kernel sigma_m clamp(D / 16, 0.25, 2) m. The defaults
  // (1 m / 2 m / 2 m) suit a 20-30 m yard; on an 8 m map they merge distinct places into one mode
  // and blur the look-point kernel over half the map (0.5 m / 1 m / 0.5 m there).
  static Options ScaledToMap(const MapBounds& bounds, Options base);

  // `localizer` must outlive the tracker. The filter starts uniform over the localizer's bounds.
  RoverTracker(const Localizer* localizer, const CameraIntrinsics& camera, const Options& options);

  // Restarts the belief uniform over a disc (a prior region); InvalidArgument for radius <= 0.
  Status InitializeInRegion(const PriorRegion& region);

  // One frame: predicts with `odometry` (null for the first frame or when the rover did not
  // report one), localizes `image` and updates the filter when the image yields an observation.
  // Errors only for bad input (an image of the wrong size, a corrupt package).
  Expected<TrackStep> Step(const OdometryIncrement* odometry, const cv::Mat& image);

  const ParticleFilter& filter() const { return filter_; }
  const Eigen::Vector2d& look_point_in_body() const { return look_; }

 private:
  const Localizer* localizer_;
  CameraIntrinsics camera_;
  Options options_;
  ParticleFilter filter_;
  Eigen::Vector2d look_;
  int steps_ = 0;
};

}  // namespace localizer
}  // namespace helimap
