#include "localizer/particle_filter.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cassert>
#include <cmath>
#include <map>
#include <sstream>
#include <utility>

namespace helimap {
namespace localizer {
namespace {

constexpr double kPi = 3.14159265358979323846;

Status Bad(const std::string& field, const std::string& why) {
  return Status::InvalidArgument("ParticleFilter::Options." + field + " " + why);
}

}  // namespace

double WrapAngle(double angle_rad) {
  double a = std::fmod(angle_rad + kPi, 2.0 * kPi);
  if (a < 0.0) a += 2.0 * kPi;
  return a - kPi;
}

Pose2 ComposePose(const Pose2& pose, const OdometryIncrement& u) {
  const double c = std::cos(pose.heading_rad);
  const double s = std::sin(pose.heading_rad);
  Pose2 out;
  out.x_m = pose.x_m + c * u.dx_m - s * u.dy_m;
  out.y_m = pose.y_m + s * u.dx_m + c * u.dy_m;
  out.heading_rad = WrapAngle(pose.heading_rad + u.dheading_rad);
  return out;
}

Status ParticleFilter::Options::Check() const {
  if (num_particles < 1) return Bad("num_particles", "must be >= 1");
  if (!(q_forward_m2_per_m >= 0.0)) return Bad("q_forward_m2_per_m", "must be >= 0");
  if (!(q_lateral_m2_per_m >= 0.0)) return Bad("q_lateral_m2_per_m", "must be >= 0");
  if (!(q_heading_rad2_per_m >= 0.0)) return Bad("q_heading_rad2_per_m", "must be >= 0");
  if (!(rotation_to_distance_m_per_rad >= 0.0)) {
    return Bad("rotation_to_distance_m_per_rad", "must be >= 0");
  }
  if (!(min_motion_m >= 0.0)) return Bad("min_motion_m", "must be >= 0");
  if (!(resample_ess_fraction > 0.0 && resample_ess_fraction <= 1.0)) {
    return Bad("resample_ess_fraction", "must be in (0, 1]");
  }
  if (!(alpha_slow >= 0.0 && alpha_slow < 1.0)) return Bad("alpha_slow", "must be in [0, 1)");
  if (!(alpha_fast > alpha_slow && alpha_fast <= 1.0)) {
    return Bad("alpha_fast", "must be in (alpha_slow, 1]");
  }
  if (!(max_injection_fraction >= 0.0 && max_injection_fraction <= 1.0)) {
    return Bad("max_injection_fraction", "must be in [0, 1]");
  }
  if (!(min_injection_fraction >= 0.0 && min_injection_fraction <= 1.0)) {
    return Bad("min_injection_fraction", "must be in [0, 1]");
  }
  if (!(proposal_fraction >= 0.0 && proposal_fraction <= 1.0)) {
    return Bad("proposal_fraction", "must be in [0, 1]");
  }
  if (!(mode_cell_m > 0.0)) return Bad("mode_cell_m", "must be > 0");
  if (!(mode_radius_m > 0.0)) return Bad("mode_radius_m", "must be > 0");
  if (!(min_mode_mass > 0.0 && min_mode_mass <= 1.0)) {
    return Bad("min_mode_mass", "must be in (0, 1]");
  }
  if (!(converged_mode_mass > 0.0 && converged_mode_mass <= 1.0)) {
    return Bad("converged_mode_mass", "must be in (0, 1]");
  }
  if (!(converged_max_std_m > 0.0)) return Bad("converged_max_std_m", "must be > 0");
  if (!(converged_max_heading_std_rad > 0.0)) {
    return Bad("converged_max_heading_std_rad", "must be > 0");
  }
  if (!(converged_min_consistency >= 0.0 && converged_min_consistency <= 1.0)) {
    return Bad("converged_min_consistency", "must be in [0, 1]");
  }
  if (converged_min_updates < 0) return Bad("converged_min_updates", "must be >= 0");
  if (!(pose_outlier_probability > 0.0 && pose_outlier_probability <= 1.0)) {
    return Bad("pose_outlier_probability", "must be in (0, 1]");
  }
  if (!(pose_gate_chi2 > 0.0)) return Bad("pose_gate_chi2", "must be > 0");
  if (!(pose_gate_min_sigma_m >= 0.0)) return Bad("pose_gate_min_sigma_m", "must be >= 0");
  if (!(pose_gate_min_sigma_rad >= 0.0)) return Bad("pose_gate_min_sigma_rad", "must be >= 0");
  if (pose_gate_max_consecutive < 0) return Bad("pose_gate_max_consecutive", "must be >= 0");
  if (!(pose_min_ess_fraction > 0.0 && pose_min_ess_fraction <= 1.0)) {
    return Bad("pose_min_ess_fraction", "must be in (0, 1]");
  }
  return Status::Ok();
}

ParticleFilter::ParticleFilter(const Options& options, const MapBounds& bounds)
    : options_(options), bounds_(bounds), rng_(options.seed) {
  assert(options_.Check().ok());
  assert(bounds_.Width() > 0.0 && bounds_.Height() > 0.0);
  InitializeUniform();
}

double ParticleFilter::Uniform01() {
  // 53 random bits -> [0, 1); mt19937_64's output sequence is fixed by the standard.
  return static_cast<double>(rng_() >> 11) * (1.0 / 9007199254740992.0);
}

double ParticleFilter::Normal() {
  // Box-Muller, pairs cached, so that the stream does not depend on the standard library.
  if (has_cached_normal_) {
    has_cached_normal_ = false;
    return cached_normal_;
  }
  double u1 = Uniform01();
  while (u1 <= 0.0) u1 = Uniform01();
  const double u2 = Uniform01();
  const double r = std::sqrt(-2.0 * std::log(u1));
  cached_normal_ = r * std::sin(2.0 * kPi * u2);
  has_cached_normal_ = true;
  return r * std::cos(2.0 * kPi * u2);
}

Pose2 ParticleFilter::RandomPose() {
  Pose2 p;
  p.x_m = bounds_.min_x_m + Uniform01() * bounds_.Width();
  p.y_m = bounds_.min_y_m + Uniform01() * bounds_.Height();
  p.heading_rad = -kPi + 2.0 * kPi * Uniform01();
  return p;
}

void ParticleFilter::ResetAverages() {
  updates_since_init_ = 0;
  w_slow_ = 0.0;
  w_fast_ = 0.0;
  last_consistency_ = 1.0;
  localized_once_ = false;
  consecutive_gated_ = 0;
}

void ParticleFilter::InitializeUniform() {
  particles_.assign(options_.num_particles, Particle{});
  const double w = 1.0 / options_.num_particles;
  for (Particle& p : particles_) {
    p.pose = RandomPose();
    p.weight = w;
  }
  ResetAverages();
  summary_ = Summarize();
  predicted_mode_mean_ = summary_.mean;
}

Status ParticleFilter::InitializeInRegion(const PriorRegion& region) {
  if (!(region.radius_m > 0.0) || !std::isfinite(region.x_m) || !std::isfinite(region.y_m)) {
    return Status::InvalidArgument("prior region needs a finite centre and a radius > 0, got (" +
                                   std::to_string(region.x_m) + ", " + std::to_string(region.y_m) +
                                   ", " + std::to_string(region.radius_m) + ")");
  }
  particles_.assign(options_.num_particles, Particle{});
  const double w = 1.0 / options_.num_particles;
  for (Particle& p : particles_) {
    // sqrt of a uniform radius fraction gives a uniform density over the disc.
    const double r = region.radius_m * std::sqrt(Uniform01());
    const double a = 2.0 * kPi * Uniform01();
    p.pose.x_m = region.x_m + r * std::cos(a);
    p.pose.y_m = region.y_m + r * std::sin(a);
    p.pose.heading_rad = -kPi + 2.0 * kPi * Uniform01();
    p.weight = w;
  }
  ResetAverages();
  summary_ = Summarize();
  predicted_mode_mean_ = summary_.mean;
  return Status::Ok();
}

Status ParticleFilter::InitializeGaussian(const Pose2& pose, const Eigen::Matrix3d& covariance) {
  Eigen::LLT<Eigen::Matrix3d> llt(covariance);
  if (llt.info() != Eigen::Success || !covariance.allFinite()) {
    return Status::InvalidArgument("initial covariance must be symmetric positive definite");
  }
  const Eigen::Matrix3d l = llt.matrixL();
  particles_.assign(options_.num_particles, Particle{});
  const double w = 1.0 / options_.num_particles;
  for (Particle& p : particles_) {
    const Eigen::Vector3d e = l * Eigen::Vector3d(Normal(), Normal(), Normal());
    p.pose.x_m = pose.x_m + e.x();
    p.pose.y_m = pose.y_m + e.y();
    p.pose.heading_rad = WrapAngle(pose.heading_rad + e.z());
    p.weight = w;
  }
  ResetAverages();
  summary_ = Summarize();
  predicted_mode_mean_ = summary_.mean;
  return Status::Ok();
}

Status ParticleFilter::SetParticles(std::vector<Particle> particles) {
  if (particles.empty()) return Status::InvalidArgument("SetParticles: empty particle set");
  double sum = 0.0;
  for (const Particle& p : particles) {
    if (!(p.weight >= 0.0) || !std::isfinite(p.weight) || !std::isfinite(p.pose.x_m) ||
        !std::isfinite(p.pose.y_m) || !std::isfinite(p.pose.heading_rad)) {
      return Status::InvalidArgument("SetParticles: non-finite pose or negative weight");
    }
    sum += p.weight;
  }
  if (!(sum > 0.0)) return Status::InvalidArgument("SetParticles: weights sum to 0");
  for (Particle& p : particles) p.weight /= sum;
  particles_ = std::move(particles);
  ResetAverages();
  summary_ = Summarize();
  predicted_mode_mean_ = summary_.mean;
  return Status::Ok();
}

void ParticleFilter::Predict(const OdometryIncrement& u) {
  const double norm = std::max(
      options_.min_motion_m, std::hypot(u.dx_m, u.dy_m) + options_.rotation_to_distance_m_per_rad *
                                                              std::abs(u.dheading_rad));
  // Eq. 4: each particle moves by a sample of N(u, Q |u|), in its own body frame.
  const double sx = std::sqrt(options_.q_forward_m2_per_m * norm);
  const double sy = std::sqrt(options_.q_lateral_m2_per_m * norm);
  const double sh = std::sqrt(options_.q_heading_rad2_per_m * norm);
  for (Particle& p : particles_) {
    OdometryIncrement noisy;
    noisy.dx_m = u.dx_m + sx * Normal();
    noisy.dy_m = u.dy_m + sy * Normal();
    noisy.dheading_rad = u.dheading_rad + sh * Normal();
    p.pose = ComposePose(p.pose, noisy);
  }
  predicted_mode_mean_ = ComposePose(predicted_mode_mean_, u);
}

bool ParticleFilter::GatesOut(const PoseMeasurement& pose, double* d2) const {
  *d2 = 0.0;
  if (!summary_.converged) return false;
  // The predicted belief: the particles around the top mode's predicted mean.
  std::vector<Particle> mode;
  for (const Particle& p : particles_) {
    if (std::hypot(p.pose.x_m - predicted_mode_mean_.x_m, p.pose.y_m - predicted_mode_mean_.y_m) <=
        options_.mode_radius_m) {
      mode.push_back(p);
    }
  }
  if (mode.empty()) return false;
  Pose2 mean;
  Eigen::Matrix3d cov;
  WeightedMeanAndCovariance(mode, &mean, &cov);
  const double sm = options_.pose_gate_min_sigma_m, sr = options_.pose_gate_min_sigma_rad;
  const Eigen::Matrix3d s = cov + pose.covariance +
                            Eigen::Vector3d(sm * sm, sm * sm, sr * sr).asDiagonal().toDenseMatrix();
  const Eigen::Vector3d d(pose.pose.x_m - mean.x_m, pose.pose.y_m - mean.y_m,
                          WrapAngle(pose.pose.heading_rad - mean.heading_rad));
  Eigen::LDLT<Eigen::Matrix3d> ldlt(s);
  if (ldlt.info() != Eigen::Success) return false;
  *d2 = d.dot(ldlt.solve(d));
  return *d2 > options_.pose_gate_chi2 && consecutive_gated_ < options_.pose_gate_max_consecutive;
}

double ParticleFilter::ApplyPoseFactor(const PoseMeasurement& pose,
                                       const Eigen::Matrix3d& information) {
  const size_t n = particles_.size();
  std::vector<double> d2(n);
  for (size_t i = 0; i < n; ++i) {
    const Pose2& p = particles_[i].pose;
    const Eigen::Vector3d d(p.x_m - pose.pose.x_m, p.y_m - pose.pose.y_m,
                            WrapAngle(p.heading_rad - pose.pose.heading_rad));
    d2[i] = d.dot(information * d);
  }
  // Progressive correction (Oudjane & Musso 2000; adaptive tempering): a measurement much sharper
  // than the particle cloud, or away from it, leaves no particle under its peak, and the robust
  // factor would be flat (eps everywhere): the measurement would be taken for an outlier although
  // only the particles are too sparse. The exponent is tempered by the largest beta in (0, 1] for
  // which the Gaussian part alone, w_i exp(-beta d_i^2 / 2), keeps an ESS of at least
  // pose_min_ess_fraction n; the next updates apply the rest.
  const auto gaussian_ess = [&](double beta) {
    double sum = 0.0, sum_sq = 0.0;
    for (size_t i = 0; i < n; ++i) {
      const double g = particles_[i].weight * std::exp(-0.5 * beta * d2[i]);
      sum += g;
      sum_sq += g * g;
    }
    return sum_sq > 0.0 ? sum * sum / sum_sq : 0.0;
  };
  const double target = options_.pose_min_ess_fraction * static_cast<double>(n);
  double beta = 1.0;
  if (gaussian_ess(1.0) < target) {
    double lo = 0.0, hi = 1.0;
    for (int it = 0; it < 40; ++it) {
      const double mid = 0.5 * (lo + hi);
      (gaussian_ess(mid) >= target ? lo : hi) = mid;
    }
    beta = lo;
  }
  const double eps = options_.pose_outlier_probability;
  std::vector<double> w(n);
  double sum = 0.0;
  for (size_t i = 0; i < n; ++i) {
    w[i] = particles_[i].weight * (eps + (1.0 - eps) * std::exp(-0.5 * beta * d2[i]));
    sum += w[i];
  }
  if (!(sum > 0.0)) return 0.0;
  for (double& x : w) x /= sum;
  for (size_t i = 0; i < n; ++i) particles_[i].weight = w[i];
  return beta;
}

Status ParticleFilter::Update(const LikelihoodFunction& likelihood,
                              const std::vector<PoseHypothesis>& hypotheses,
                              const PoseMeasurement* pose) {
  Eigen::Matrix3d pose_information = Eigen::Matrix3d::Zero();
  if (pose != nullptr) {
    Eigen::LLT<Eigen::Matrix3d> llt(pose->covariance);
    if (llt.info() != Eigen::Success || !pose->covariance.allFinite() ||
        !std::isfinite(pose->pose.x_m) || !std::isfinite(pose->pose.y_m) ||
        !std::isfinite(pose->pose.heading_rad)) {
      return Status::InvalidArgument(
          "pose measurement with a non-finite value or a covariance that is not positive definite");
    }
    pose_information = llt.solve(Eigen::Matrix3d::Identity());
  }
  for (const PoseHypothesis& h : hypotheses) {
    if (!(h.weight > 0.0) || !std::isfinite(h.weight) || !h.covariance.allFinite() ||
        !std::isfinite(h.mean.x_m) || !std::isfinite(h.mean.y_m)) {
      return Status::InvalidArgument("pose hypothesis with a non-finite value or weight <= 0");
    }
  }
  const size_t n = particles_.size();
  // No likelihood: the observation has no image-similarity evidence (only, perhaps, a pose); the
  // weights and the AMCL averages are left to the pose. A constant likelihood would instead read
  // as "inconsistent with the belief" and inject random particles and drop the converged flag.
  const bool has_likelihood = static_cast<bool>(likelihood);
  std::vector<double> l(n, 1.0);
  for (size_t i = 0; i < n && has_likelihood; ++i) {
    l[i] = likelihood(particles_[i].pose);
    if (!(l[i] >= 0.0) || !std::isfinite(l[i])) {
      std::ostringstream msg;
      msg << "likelihood returned " << l[i] << " at particle " << i << " ("
          << particles_[i].pose.x_m << ", " << particles_[i].pose.y_m
          << "); it must be finite and >= 0";
      return Status::InvalidArgument(msg.str());
    }
  }
  // Eq. 5, and w_avg = sum_i w_i p(z | x_i) (with normalized prior weights), the expected
  // likelihood of the observation under the predicted belief.
  double w_avg = 0.0;
  for (size_t i = 0; i < n; ++i) w_avg += particles_[i].weight * l[i];
  if (w_avg > 0.0) {
    for (size_t i = 0; i < n; ++i) particles_[i].weight *= l[i] / w_avg;
  }
  double pose_d2 = 0.0;
  const bool gated = pose != nullptr && GatesOut(*pose, &pose_d2);
  const bool apply_pose = pose != nullptr && !gated;
  consecutive_gated_ = gated ? consecutive_gated_ + 1 : 0;
  double tempering = 0.0;
  if (apply_pose) tempering = ApplyPoseFactor(*pose, pose_information);
  double sum_sq = 0.0;
  for (const Particle& p : particles_) sum_sq += p.weight * p.weight;
  const double ess = sum_sq > 0.0 ? 1.0 / sum_sq : 0.0;

  // Consistency of this observation with the belief, relative to the long-run average likelihood
  // (before this update folds in): a kidnapped rover's first observation makes it drop at once.
  const double w_slow_before = w_slow_;
  // Until the belief has first concentrated, the likelihood is low because the particles are spread
  // everywhere, not because the rover was moved: the averages only start once it is localized, so
  // that w_slow does not remember the global-localization phase.
  if (!has_likelihood) {
    // Nothing to average (see above).
  } else if (!localized_once_ || w_slow_ <= 0.0) {
    w_slow_ = w_avg;
    w_fast_ = w_avg;
  } else {
    w_slow_ += options_.alpha_slow * (w_avg - w_slow_);
    w_fast_ += options_.alpha_fast * (w_avg - w_fast_);
  }
  if (has_likelihood) {
    last_consistency_ =
        w_slow_before > 0.0 ? std::min(1.0, w_avg / w_slow_before) : (w_avg > 0.0 ? 1.0 : 0.0);
  }
  ++updates_since_init_;

  double inject = 0.0;
  if (!has_likelihood) {
    // No injection without similarity evidence.
  } else if (options_.alpha_slow > 0.0 && w_slow_ > 0.0) {
    inject = std::max(0.0, 1.0 - w_fast_ / w_slow_);
  } else if (options_.alpha_slow > 0.0 && w_avg <= 0.0) {
    inject = 1.0;  // Nothing is consistent with the observation.
  }
  inject = std::min(inject, options_.max_injection_fraction);
  if (inject < options_.min_injection_fraction) inject = 0.0;
  const int num_random = static_cast<int>(std::lround(inject * static_cast<double>(n)));

  const bool resample =
      ess < options_.resample_ess_fraction * static_cast<double>(n) || num_random > 0;
  if (resample) LowVarianceResample(num_random, hypotheses);

  summary_ = Summarize();
  if (!summary_.modes.empty() && summary_.modes[0].mass >= options_.converged_mode_mass) {
    localized_once_ = true;
  }
  summary_.effective_sample_size = ess;
  summary_.average_likelihood = has_likelihood ? w_avg : 0.0;
  summary_.slow_average = w_slow_;
  summary_.fast_average = w_fast_;
  summary_.injection_fraction = static_cast<double>(num_random) / static_cast<double>(n);
  summary_.resampled = resample;
  summary_.pose_applied = apply_pose;
  summary_.pose_gated = gated;
  summary_.pose_mahalanobis_sq = pose_d2;
  summary_.pose_tempering = tempering;
  predicted_mode_mean_ = summary_.mean;
  return Status::Ok();
}

Pose2 ParticleFilter::SampleHypothesis(const std::vector<PoseHypothesis>& hypotheses,
                                       double total_weight) {
  double pick = Uniform01() * total_weight;
  size_t k = 0;
  while (k + 1 < hypotheses.size() && pick >= hypotheses[k].weight) {
    pick -= hypotheses[k].weight;
    ++k;
  }
  const PoseHypothesis& h = hypotheses[k];
  // Cholesky of a possibly semi-definite covariance: fall back to the diagonal.
  Eigen::LLT<Eigen::Matrix3d> llt(h.covariance);
  Eigen::Matrix3d l = llt.matrixL();
  if (llt.info() != Eigen::Success) {
    l = h.covariance.diagonal().cwiseMax(0.0).cwiseSqrt().asDiagonal();
  }
  const Eigen::Vector3d e = l * Eigen::Vector3d(Normal(), Normal(), Normal());
  return {h.mean.x_m + e.x(), h.mean.y_m + e.y(), WrapAngle(h.mean.heading_rad + e.z())};
}

void ParticleFilter::LowVarianceResample(int num_random,
                                         const std::vector<PoseHypothesis>& hypotheses) {
  const int n = static_cast<int>(particles_.size());
  double total_h = 0.0;
  for (const PoseHypothesis& h : hypotheses) total_h += h.weight;
  const int num_proposed =
      hypotheses.empty()
          ? 0
          : std::min(n - num_random, static_cast<int>(std::lround(options_.proposal_fraction * n)));
  // Probabilistic Robotics Table 4.4: one random offset, m equally spaced pointers into the
  // cumulative weights; O(n), lower variance than n independent draws.
  const int m = n - num_random - num_proposed;
  std::vector<Particle> out;
  out.reserve(n);
  if (m > 0) {
    const double step = 1.0 / m;
    const double r = Uniform01() * step;
    double c = particles_[0].weight;
    int i = 0;
    for (int k = 0; k < m; ++k) {
      const double target = r + k * step;
      while (target > c && i < n - 1) {
        ++i;
        c += particles_[i].weight;
      }
      out.push_back({particles_[i].pose, 0.0});
    }
  }
  for (int k = 0; k < num_proposed; ++k)
    out.push_back({SampleHypothesis(hypotheses, total_h), 0.0});
  // Injected particles come half from the observation's suggestions (when there are any), half
  // from the whole map, so that wrong suggestions cannot hide the truth forever.
  for (int k = 0; k < num_random; ++k) {
    const bool from_hypotheses = !hypotheses.empty() && Uniform01() < 0.5;
    out.push_back({from_hypotheses ? SampleHypothesis(hypotheses, total_h) : RandomPose(), 0.0});
  }
  const double w = 1.0 / n;
  for (Particle& p : out) p.weight = w;
  particles_ = std::move(out);
}

void WeightedMeanAndCovariance(const std::vector<Particle>& particles, Pose2* mean,
                               Eigen::Matrix3d* covariance) {
  double sw = 0.0, sx = 0.0, sy = 0.0, sc = 0.0, ss = 0.0;
  for (const Particle& p : particles) {
    sw += p.weight;
    sx += p.weight * p.pose.x_m;
    sy += p.weight * p.pose.y_m;
    sc += p.weight * std::cos(p.pose.heading_rad);
    ss += p.weight * std::sin(p.pose.heading_rad);
  }
  Pose2 m;
  if (sw > 0.0) {
    m.x_m = sx / sw;
    m.y_m = sy / sw;
    m.heading_rad = std::atan2(ss, sc);
  }
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  if (sw > 0.0) {
    for (const Particle& p : particles) {
      const Eigen::Vector3d d(p.pose.x_m - m.x_m, p.pose.y_m - m.y_m,
                              WrapAngle(p.pose.heading_rad - m.heading_rad));
      cov += p.weight * d * d.transpose();
    }
    cov /= sw;
  }
  if (mean != nullptr) *mean = m;
  if (covariance != nullptr) *covariance = cov;
}

std::vector<BeliefMode> FindModes(const std::vector<Particle>& particles, double cell_m,
                                  double radius_m, double min_mass) {
  struct Cell {
    double mass = 0.0;
    double sx = 0.0;
    double sy = 0.0;
  };
  std::map<std::pair<long long, long long>, Cell> grid;
  double total = 0.0;
  for (const Particle& p : particles) {
    const auto key = std::make_pair(static_cast<long long>(std::floor(p.pose.x_m / cell_m)),
                                    static_cast<long long>(std::floor(p.pose.y_m / cell_m)));
    Cell& c = grid[key];
    c.mass += p.weight;
    c.sx += p.weight * p.pose.x_m;
    c.sy += p.weight * p.pose.y_m;
    total += p.weight;
  }
  if (!(total > 0.0)) return {};

  // Peaks: cells whose own mass is the largest of their 3x3 neighbourhood and whose 3x3 sum holds
  // min_mass of the total. Ties are broken by the key order so that plateaus give one peak.
  struct Peak {
    double mass;
    double x_m;
    double y_m;
  };
  std::vector<Peak> peaks;
  for (const auto& [key, cell] : grid) {
    bool is_max = true;
    Cell sum;
    for (long long dx = -1; dx <= 1 && is_max; ++dx) {
      for (long long dy = -1; dy <= 1; ++dy) {
        const auto it = grid.find({key.first + dx, key.second + dy});
        if (it == grid.end()) continue;
        const Cell& o = it->second;
        if ((dx != 0 || dy != 0) &&
            (o.mass > cell.mass || (o.mass == cell.mass && it->first < key))) {
          is_max = false;
          break;
        }
        sum.mass += o.mass;
        sum.sx += o.sx;
        sum.sy += o.sy;
      }
    }
    if (!is_max || sum.mass < min_mass * total) continue;
    peaks.push_back({sum.mass, sum.sx / sum.mass, sum.sy / sum.mass});
  }
  std::sort(peaks.begin(), peaks.end(), [](const Peak& a, const Peak& b) {
    if (a.mass != b.mass) return a.mass > b.mass;
    if (a.x_m != b.x_m) return a.x_m < b.x_m;
    return a.y_m < b.y_m;
  });
  std::vector<Peak> kept;
  for (const Peak& p : peaks) {
    bool near = false;
    for (const Peak& k : kept) {
      if (std::hypot(p.x_m - k.x_m, p.y_m - k.y_m) < 2.0 * radius_m) near = true;
    }
    if (!near) kept.push_back(p);
  }

  // Each particle joins the nearest kept peak within radius_m.
  std::vector<std::vector<Particle>> members(kept.size());
  for (const Particle& p : particles) {
    int best = -1;
    double best_d = radius_m;
    for (size_t k = 0; k < kept.size(); ++k) {
      const double d = std::hypot(p.pose.x_m - kept[k].x_m, p.pose.y_m - kept[k].y_m);
      if (d <= best_d) {
        best_d = d;
        best = static_cast<int>(k);
      }
    }
    if (best >= 0) members[best].push_back(p);
  }
  std::vector<BeliefMode> modes;
  for (const auto& set : members) {
    if (set.empty()) continue;
    BeliefMode mode;
    WeightedMeanAndCovariance(set, &mode.mean, &mode.covariance);
    for (const Particle& p : set) mode.mass += p.weight;
    mode.mass /= total;
    mode.num_particles = static_cast<int>(set.size());
    if (mode.mass >= min_mass) modes.push_back(mode);
  }
  std::sort(modes.begin(), modes.end(),
            [](const BeliefMode& a, const BeliefMode& b) { return a.mass > b.mass; });
  return modes;
}

BeliefSummary ParticleFilter::Summarize() const {
  BeliefSummary s;
  s.step = updates_since_init_;
  WeightedMeanAndCovariance(particles_, &s.global_mean, &s.global_covariance);
  s.modes =
      FindModes(particles_, options_.mode_cell_m, options_.mode_radius_m, options_.min_mode_mass);
  s.num_modes = static_cast<int>(s.modes.size());
  if (!s.modes.empty()) {
    s.mean = s.modes[0].mean;
    s.covariance = s.modes[0].covariance;
  } else {
    s.mean = s.global_mean;
    s.covariance = s.global_covariance;
  }
  const double top_mass = s.modes.empty() ? 0.0 : s.modes[0].mass;
  const double consistency = updates_since_init_ > 0 ? last_consistency_ : 0.0;
  s.confidence = std::clamp(top_mass * consistency, 0.0, 1.0);
  if (!s.modes.empty()) {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(s.covariance.topLeftCorner<2, 2>());
    const double std_m = std::sqrt(std::max(0.0, eig.eigenvalues().maxCoeff()));
    const double heading_std_rad = std::sqrt(std::max(0.0, s.covariance(2, 2)));
    s.converged = top_mass >= options_.converged_mode_mass &&
                  std_m <= options_.converged_max_std_m &&
                  heading_std_rad <= options_.converged_max_heading_std_rad &&
                  consistency >= options_.converged_min_consistency &&
                  updates_since_init_ >= options_.converged_min_updates;
  }
  s.slow_average = w_slow_;
  s.fast_average = w_fast_;
  return s;
}

}  // namespace localizer
}  // namespace helimap
