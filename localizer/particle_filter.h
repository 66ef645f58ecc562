// Monte Carlo localization of a rover on a copter-generated map.
//
// The rover paper (JPL, "localization of a Mars rover in Mars-helicopter-generated maps", Sec. 4)
// represents the belief b_k = p(x_k | z_0:k) over the rover state x = (x_m, y_m, heading_rad) on
// the map's ground plane by n weighted particles and runs the Bayesian recursion
//
//   predict   b-_{k+1}(x) = conv(b_k(x), N(u_k, Q |u_k|))          (Eq. 4)
//   update    b'_{k+1}(x) = b-_{k+1}(x) p(z_{k+1} | x)              (Eq. 5)
//   resample  b_{k+1}    = tau_s(b'_{k+1})                          (Eq. 6)
//
// This class implements that recursion and the pieces the paper leaves open:
//  - Predict() samples each particle's motion in its own body frame from N(u, Q |u|), where |u| is
//    the travelled distance plus a rotation term (so turning on the spot is noisy too).
//  - Update() multiplies the weights by a caller-supplied likelihood evaluated at every particle;
//    the filter knows nothing about images. The observation model (image similarity evaluated
//    where the camera looks, a PnP pose) lives in observation_model.h.
//  - Resampling is low-variance (systematic, Probabilistic Robotics Table 4.4) and happens only
//    when the effective sample size 1 / sum w_i^2 drops below a fraction of n.
//  - Random particles are injected when the average likelihood collapses, with AMCL's slow and fast
//    running averages (Probabilistic Robotics Table 8.3, "Augmented MCL"): a fraction
//    max(0, 1 - w_fast / w_slow) of the resampled set is drawn uniformly over the map, so a
//    kidnapped rover recovers. The averages start once the belief first has a dominant mode: during
//    global localization a low likelihood means "spread out", not "moved".
//  - A metric pose (PnP) can enter Update() as a PoseMeasurement: a robust, gated Gaussian factor
//    in (x, y, heading) multiplied into the weights beside the likelihood (issue 14; see below).
//  - The belief is summarized by its modes (weighted grid histogram, local maxima with enough mass,
//    non-maximum suppression), the mean and covariance of the strongest mode and of all particles,
//    a converged flag and a confidence in [0, 1].
//
// Everything is deterministic for a given seed: the random stream is a std::mt19937_64 (whose
// sequence the C++ standard fixes) with in-house uniform and normal transforms.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace localizer {

// A rover pose on the map's ground plane: position in metres in the map frame and heading = angle
// of the body x axis from the map's +x axis, counter-clockwise, radians.
struct Pose2 {
  double x_m = 0.0;
  double y_m = 0.0;
  double heading_rad = 0.0;
};

// An odometry increment from step k-1 to step k, expressed in the body frame at step k-1
// (x forward, y left), as in the simulator's odometry.csv.
struct OdometryIncrement {
  double dx_m = 0.0;
  double dy_m = 0.0;
  double dheading_rad = 0.0;
};

// An axis-aligned rectangle on the map ground plane, metres.
struct MapBounds {
  double min_x_m = 0.0;
  double min_y_m = 0.0;
  double max_x_m = 0.0;
  double max_y_m = 0.0;
  bool Contains(double x_m, double y_m) const {
    return x_m >= min_x_m && x_m <= max_x_m && y_m >= min_y_m && y_m <= max_y_m;
  }
  double Width() const { return max_x_m - min_x_m; }
  double Height() const { return max_y_m - min_y_m; }
};

// A circular prior region: the rover is believed to be within radius_m of (x_m, y_m).
struct PriorRegion {
  double x_m = 0.0;
  double y_m = 0.0;
  double radius_m = 0.0;
};

// Wraps an angle to [-pi, pi).
double WrapAngle(double angle_rad);

// Composes a pose with a body-frame increment: the pose reached by moving `u` from `pose`.
Pose2 ComposePose(const Pose2& pose, const OdometryIncrement& u);

// One hypothesis of the belief. `weight` is normalized over the particle set (sums to 1).
struct Particle {
  Pose2 pose;
  double weight = 0.0;
};

// A concentration of belief: the weighted mean and covariance of the particles near one local
// maximum of the particle density.
struct BeliefMode {
  Pose2 mean;                  // Weighted mean; heading is a circular mean.
  Eigen::Matrix3d covariance;  // Of (x_m, y_m, heading_rad), m^2 / m rad / rad^2.
  double mass = 0.0;           // Sum of the member particles' weights, in [0, 1].
  int num_particles = 0;       // Member particles.
};

// What the filter believes after a step.
struct BeliefSummary {
  int step = 0;                        // Number of Update() calls so far.
  Pose2 mean;                          // Estimate: the strongest mode's mean (or the global mean
                                       // when there is no mode).
  Eigen::Matrix3d covariance;          // Covariance of `mean`'s mode (or global), see BeliefMode.
  Pose2 global_mean;                   // Weighted mean of all particles.
  Eigen::Matrix3d global_covariance;   // Weighted covariance of all particles.
  std::vector<BeliefMode> modes;       // Sorted by mass, descending. Empty: belief is diffuse.
  int num_modes = 0;                   // modes.size().
  bool converged = false;              // One dominant, compact mode consistent with observations.
  double confidence = 0.0;             // In [0, 1]: top-mode mass x observation consistency.
  double effective_sample_size = 0.0;  // 1 / sum w_i^2 after the last update, before resampling.
  double average_likelihood = 0.0;     // sum w_i p(z | x_i) of the last update (AMCL's w_avg).
  double slow_average = 0.0;           // AMCL w_slow after the last update.
  double fast_average = 0.0;           // AMCL w_fast after the last update.
  double injection_fraction = 0.0;     // Fraction of particles replaced by random ones this step.
  bool resampled = false;              // Whether the last update resampled.
  bool pose_applied = false;           // The last update applied a pose measurement.
  bool pose_gated = false;             // The last update's pose measurement was gated out.
  double pose_mahalanobis_sq = 0.0;    // Its squared distance from the belief (when gated or
                                       // tested against a converged belief), 3 DoF.
  double pose_tempering = 0.0;         // beta of the applied factor (1: the full measurement).
};

// Likelihood p(z | x) of the current observation at a particle pose; must return a finite value
// >= 0. It is called once per particle per Update(), from the calling thread.
using LikelihoodFunction = std::function<double(const Pose2& pose)>;

// A pose the observation itself suggests (e.g. a PnP pose, or a matched map image's footprint),
// as a Gaussian with a relative weight. Update() may draw some particles from these ("sensor
// resetting", Lenser & Veloso 2000; the dual proposal of Mixture MCL, Thrun et al. 2001), which
// finds the right place far faster than waiting for the prediction to land a particle there.
struct PoseHypothesis {
  Pose2 mean;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();  // Of (x_m, y_m, heading_rad).
  double weight = 1.0;                                       // Relative, > 0.
};

// A metric pose measurement z = (x, y, heading) of the rover with its covariance, e.g. a PnP pose
// (pnp.h) projected to the ground plane. Update() multiplies each particle's weight by the robust
// factor
//
//   f(x) = eps + (1 - eps) exp(-d(x)^T S^-1 d(x) / 2),   d(x) = (x - z_x, y - z_y, wrap(h - z_h)),
//
// with eps = Options::pose_outlier_probability and S = `covariance` (the exponent tempered when the
// particles cannot carry the whole measurement at once, see pose_min_ess_fraction): a Gaussian
// measurement next to the image-similarity likelihood, in a mixture with "the measurement is
// wrong, only the similarity speaks" (eps), so that one wrong PnP cannot wipe out the belief. Once
// the belief has converged, a measurement whose Mahalanobis distance from the belief's predicted
// mode exceeds Options::pose_gate_chi2 is gated out (not applied).
struct PoseMeasurement {
  Pose2 pose;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();  // Of (x_m, y_m, heading_rad); SPD.
};

class ParticleFilter {
 public:
  struct Options {
    int num_particles = 2000;  // Number of particles n.
    uint64_t seed = 1;         // Seed of the random stream; same seed, same run.
    // Motion noise Q |u|: per-unit-of-motion variances of the sampled increment in the body frame.
    double q_forward_m2_per_m = 0.01;             // Var of dx per metre of |u|, m^2/m.
    double q_lateral_m2_per_m = 0.01;             // Var of dy per metre of |u|, m^2/m.
    double q_heading_rad2_per_m = 0.003;          // Var of dheading per metre of |u|, rad^2/m.
    double rotation_to_distance_m_per_rad = 1.0;  // |u| = |(dx,dy)| + this * |dheading|, m/rad.
    double min_motion_m = 0.0;           // |u| is at least this, so a standing rover diffuses, m.
    double resample_ess_fraction = 0.5;  // Resample when ESS < this * n, in (0, 1].
    // AMCL random injection: exponential running averages of the likelihood.
    double alpha_slow = 0.05;              // Slow average rate, in (0, 1); 0 disables injection.
    double alpha_fast = 0.5;               // Fast average rate, in (alpha_slow, 1].
    double max_injection_fraction = 0.5;   // Cap on the injected fraction per step, in [0, 1].
    double min_injection_fraction = 0.02;  // Injections below this are skipped, in [0, 1].
    double proposal_fraction = 0.05;       // With hypotheses, this fraction of every resampled set
                                           // is drawn from them, in [0, 1].
    // Mode clustering and the converged flag.
    double mode_cell_m = 1.0;          // Histogram cell for mode finding, m.
    double mode_radius_m = 2.0;        // Particles within this of a peak form its mode, m.
    double min_mode_mass = 0.05;       // A peak needs this weight fraction to count as a mode.
    double converged_mode_mass = 0.8;  // Converged needs the top mode to hold this mass.
    double converged_max_std_m = 0.5;  // ... and a position std (sqrt of the larger eigenvalue)
                                       // below this, m.
    double converged_max_heading_std_rad = 0.1;  // ... and a heading std below this, rad.
    double converged_min_consistency = 0.3;      // ... and w_avg / w_slow at least this.
    int converged_min_updates = 3;               // ... and at least this many updates since init.
    // Pose measurements (PoseMeasurement).
    double pose_outlier_probability = 0.01;  // eps of the robust factor, in (0, 1].
    double pose_gate_chi2 = 16.27;           // Gate once converged: d^2 (3 DoF) above this is
                                             // ignored (16.27: chi-square 99.9 %), > 0.
    // The gate's covariance is the belief mode's plus the measurement's plus these floors, so that
    // a particle cloud narrower than the true error does not reject good measurements.
    double pose_gate_min_sigma_m = 0.1;      // m, >= 0.
    double pose_gate_min_sigma_rad = 0.035;  // rad, >= 0.
    // Progressive correction: the factor's exponent is tempered (times beta in (0, 1]) so that
    // the ESS of its Gaussian part, w_i exp(-beta d_i^2 / 2), stays at least this fraction of n,
    // in (0, 1] (BeliefSummary::pose_tempering).
    double pose_min_ess_fraction = 0.05;
    // After this many gated-out measurements in a row the next one is applied (the belief, not
    // the sensor, may be wrong), >= 0.
    int pose_gate_max_consecutive = 3;

    // Returns OK or InvalidArgument naming the first bad field.
    Status Check() const;
  };

  // `bounds` is the map region random particles are drawn from (non-empty).
  ParticleFilter(const Options& options, const MapBounds& bounds);

  // Spreads the particles uniformly over the map bounds, headings uniform, equal weights.
  void InitializeUniform();
  // Spreads the particles uniformly over a disc (clipped to nothing: the disc may leave the map),
  // headings uniform. InvalidArgument if the radius is not positive.
  Status InitializeInRegion(const PriorRegion& region);
  // Draws the particles from a Gaussian around `pose` with covariance `covariance` (x, y, heading).
  Status InitializeGaussian(const Pose2& pose, const Eigen::Matrix3d& covariance);
  // Replaces the particle set (weights are renormalized). InvalidArgument if empty or weights bad.
  Status SetParticles(std::vector<Particle> particles);

  // Moves every particle by `u` plus noise drawn from N(0, Q |u|) in the particle's body frame.
  void Predict(const OdometryIncrement& u);

  // Multiplies the weights by `likelihood` at every particle, renormalizes, updates the AMCL
  // averages, resamples when the ESS is low or particles must be injected, and summarizes the
  // belief. InvalidArgument (and no change) if the likelihood returns a negative or non-finite
  // value. If every likelihood is 0 the weights are kept and w_avg = 0 (the injection reacts).
  // With `hypotheses` (may be empty), half of the injected particles are drawn from them instead of
  // uniformly over the map, and options.proposal_fraction of every resampled set is drawn from
  // them.
  //
  // With `pose` (may be null), the weights are also multiplied by the robust Gaussian factor of
  // PoseMeasurement unless the gate rejects it (BeliefSummary::pose_gated). The AMCL averages and
  // the consistency use `likelihood` alone, so that a sharp pose factor does not make them jump.
  // An empty `likelihood` (an observation with a pose but no image-similarity evidence) leaves the
  // weights to the pose and the averages, the consistency and the injection as they were.
  Status Update(const LikelihoodFunction& likelihood,
                const std::vector<PoseHypothesis>& hypotheses = {},
                const PoseMeasurement* pose = nullptr);

  // The summary after the last Update() (or initialization).
  const BeliefSummary& Summary() const { return summary_; }
  const std::vector<Particle>& particles() const { return particles_; }
  const Options& options() const { return options_; }
  const MapBounds& bounds() const { return bounds_; }

  // Recomputes the summary (modes, mean, covariance, flags) from the current particles.
  BeliefSummary Summarize() const;

  // Whether the next Update() would gate `pose` out: the belief has converged and the squared
  // Mahalanobis distance *d2 between `pose` and the predicted top mode (covariance: the mode's +
  // the measurement's + the gate floors) exceeds pose_gate_chi2, and fewer than
  // pose_gate_max_consecutive measurements in a row were gated out before.
  bool GatesOut(const PoseMeasurement& pose, double* d2) const;

 private:
  double Uniform01();
  double Normal();
  Pose2 RandomPose();
  void LowVarianceResample(int num_random, const std::vector<PoseHypothesis>& hypotheses);
  Pose2 SampleHypothesis(const std::vector<PoseHypothesis>& hypotheses, double total_weight);
  void ResetAverages();
  // Multiplies the weights by the (tempered) robust factor of `pose`; returns beta.
  double ApplyPoseFactor(const PoseMeasurement& pose, const Eigen::Matrix3d& information);

  Options options_;
  MapBounds bounds_;
  std::mt19937_64 rng_;
  std::vector<Particle> particles_;
  BeliefSummary summary_;
  int updates_since_init_ = 0;
  double w_slow_ = 0.0;
  double w_fast_ = 0.0;
  double last_consistency_ = 1.0;
  bool localized_once_ = false;  // The belief has had a dominant mode since initialization.
  Pose2 predicted_mode_mean_;    // The top mode's mean carried through Predict().
  int consecutive_gated_ = 0;    // Pose measurements gated out in a row.
  bool has_cached_normal_ = false;
  double cached_normal_ = 0.0;
};

// Finds the modes of a weighted particle set (exposed for tests and the plotter): a weighted grid
// histogram with cells of `cell_m`, peaks that are the maximum of their 3x3 neighbourhood and hold
// at least `min_mass` (3x3 sum), suppressed when within 2 * radius_m of a stronger peak; each
// mode's statistics are over the particles within `radius_m` of its peak's weighted centre.
std::vector<BeliefMode> FindModes(const std::vector<Particle>& particles, double cell_m,
                                  double radius_m, double min_mass);

// Weighted mean (circular for heading) and covariance of the given particles (weights need not sum
// to 1; their sum must be positive).
void WeightedMeanAndCovariance(const std::vector<Particle>& particles, Pose2* mean,
                               Eigen::Matrix3d* covariance);

}  // namespace localizer
}  // namespace helimap
