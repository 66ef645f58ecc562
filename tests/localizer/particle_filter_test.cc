#include "localizer/particle_filter.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace helimap {
namespace localizer {
namespace {

constexpr double kPi = 3.14159265358979323846;

double PositionError(const Pose2& a, const Pose2& b) {
  return std::hypot(a.x_m - b.x_m, a.y_m - b.y_m);
}

// A synthetic observation shaped like the real observation model: around each place that the
// terrain resembles (the truth and its look-alikes), a coarse bump in position (image similarity,
// metres) plus a sharp one in position and heading (a PnP pose, decimetres and degrees), over a
// floor.
constexpr double kFineSigmaM = 0.3;
constexpr double kFineSigmaRad = 0.05;
LikelihoodFunction Bumps(const std::vector<Pose2>& places, double sigma_m, double floor) {
  return [=](const Pose2& p) {
    double best = 0.0;
    for (const Pose2& c : places) {
      const double d2 = std::pow(p.x_m - c.x_m, 2) + std::pow(p.y_m - c.y_m, 2);
      const double dh = WrapAngle(p.heading_rad - c.heading_rad);
      const double coarse = std::exp(-0.5 * d2 / (sigma_m * sigma_m));
      const double fine = std::exp(-0.5 * d2 / (kFineSigmaM * kFineSigmaM)) *
                          std::exp(-0.5 * dh * dh / (kFineSigmaRad * kFineSigmaRad));
      best = std::max(best, coarse + 20.0 * fine);
    }
    return floor + best;
  };
}

// The poses the same observation suggests (what a PnP solution would hand the filter).
std::vector<PoseHypothesis> Suggestions(const std::vector<Pose2>& places) {
  std::vector<PoseHypothesis> out;
  for (const Pose2& c : places) {
    PoseHypothesis h;
    h.mean = c;
    h.covariance = Eigen::Vector3d(kFineSigmaM * kFineSigmaM, kFineSigmaM * kFineSigmaM,
                                   kFineSigmaRad * kFineSigmaRad)
                       .asDiagonal();
    out.push_back(h);
  }
  return out;
}

// A rover that drives a lawnmower-ish path with noisy odometry, deterministic per seed.
struct Rover {
  explicit Rover(uint64_t seed, Pose2 start) : rng(seed), truth(start) {}
  // Moves the true rover and returns the (noisy) odometry reading of the move.
  OdometryIncrement Step(double forward_m, double turn_rad) {
    OdometryIncrement u{forward_m, 0.0, turn_rad};
    truth = ComposePose(truth, u);
    std::normal_distribution<double> n(0.0, 1.0);
    return {forward_m + 0.02 * n(rng), 0.02 * n(rng), turn_rad + 0.01 * n(rng)};
  }
  std::mt19937_64 rng;
  Pose2 truth;
};

const MapBounds kMap{0.0, 0.0, 60.0, 60.0};

ParticleFilter::Options TestOptions(uint64_t seed) {
  ParticleFilter::Options o;
  o.num_particles = 3000;
  o.seed = seed;
  return o;
}

TEST(ParticleFilter, DefaultOptionsPassCheck) {
  EXPECT_TRUE(ParticleFilter::Options().Check().ok());
}

TEST(ParticleFilter, CheckNamesTheBadField) {
  ParticleFilter::Options o;
  o.num_particles = 0;
  Status s = o.Check();
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("num_particles"), std::string::npos) << s.message();
  o = ParticleFilter::Options();
  o.alpha_fast = o.alpha_slow;
  s = o.Check();
  EXPECT_NE(s.message().find("alpha_fast"), std::string::npos) << s.message();
  o = ParticleFilter::Options();
  o.resample_ess_fraction = 0.0;
  s = o.Check();
  EXPECT_NE(s.message().find("resample_ess_fraction"), std::string::npos) << s.message();
  o = ParticleFilter::Options();
  o.q_forward_m2_per_m = -1.0;
  EXPECT_FALSE(o.Check().ok());
  o = ParticleFilter::Options();
  o.pose_outlier_probability = 0.0;
  s = o.Check();
  EXPECT_NE(s.message().find("pose_outlier_probability"), std::string::npos) << s.message();
  o = ParticleFilter::Options();
  o.pose_gate_chi2 = 0.0;
  s = o.Check();
  EXPECT_NE(s.message().find("pose_gate_chi2"), std::string::npos) << s.message();
}

TEST(ParticleFilter, WrapAndCompose) {
  EXPECT_NEAR(WrapAngle(3.0 * kPi), -kPi, 1e-12);
  EXPECT_NEAR(WrapAngle(-0.5), -0.5, 1e-12);
  EXPECT_NEAR(WrapAngle(2.0 * kPi + 0.25), 0.25, 1e-12);
  const Pose2 p = ComposePose({1.0, 2.0, kPi / 2}, {2.0, 1.0, 0.5});
  EXPECT_NEAR(p.x_m, 0.0, 1e-12);  // Forward is +y, left is -x.
  EXPECT_NEAR(p.y_m, 4.0, 1e-12);
  EXPECT_NEAR(p.heading_rad, kPi / 2 + 0.5, 1e-12);
}

TEST(ParticleFilter, PredictNoiseMatchesQTimesMotion) {
  ParticleFilter::Options o;
  o.num_particles = 40000;
  o.q_forward_m2_per_m = 0.02;
  o.q_lateral_m2_per_m = 0.005;
  o.q_heading_rad2_per_m = 0.001;
  o.rotation_to_distance_m_per_rad = 2.0;
  ParticleFilter pf(o, kMap);
  // All particles at one pose facing +y, so body forward noise shows up in y.
  std::vector<Particle> set(o.num_particles, Particle{{10.0, 20.0, kPi / 2}, 1.0});
  ASSERT_TRUE(pf.SetParticles(set).ok());
  const OdometryIncrement u{3.0, 0.0, 0.5};  // |u| = 3 + 2 * 0.5 = 4.
  pf.Predict(u);
  double mx = 0, my = 0, mh = 0;
  for (const Particle& p : pf.particles()) {
    mx += p.pose.x_m;
    my += p.pose.y_m;
    mh += p.pose.heading_rad;
  }
  const double n = o.num_particles;
  mx /= n;
  my /= n;
  mh /= n;
  double vx = 0, vy = 0, vh = 0;
  for (const Particle& p : pf.particles()) {
    vx += std::pow(p.pose.x_m - mx, 2);
    vy += std::pow(p.pose.y_m - my, 2);
    vh += std::pow(p.pose.heading_rad - mh, 2);
  }
  vx /= n;
  vy /= n;
  vh /= n;
  EXPECT_NEAR(mx, 10.0, 0.01);
  EXPECT_NEAR(my, 23.0, 0.01);
  EXPECT_NEAR(mh, kPi / 2 + 0.5, 0.002);
  // Lateral (world x) and forward (world y) variances: Q * |u|, within 4% at n = 40000.
  EXPECT_NEAR(vx, 0.005 * 4.0, 0.04 * 0.005 * 4.0);
  EXPECT_NEAR(vy, 0.02 * 4.0, 0.04 * 0.02 * 4.0);
  EXPECT_NEAR(vh, 0.001 * 4.0, 0.04 * 0.001 * 4.0);
}

TEST(ParticleFilter, ZeroMotionIsNoiseFreeUnlessFloorSet) {
  ParticleFilter::Options o;
  o.num_particles = 100;
  ParticleFilter pf(o, kMap);
  const std::vector<Particle> before = pf.particles();
  pf.Predict({0.0, 0.0, 0.0});
  for (size_t i = 0; i < before.size(); ++i) {
    EXPECT_EQ(before[i].pose.x_m, pf.particles()[i].pose.x_m);
  }
  o.min_motion_m = 0.5;
  ParticleFilter pf2(o, kMap);
  const std::vector<Particle> before2 = pf2.particles();
  pf2.Predict({0.0, 0.0, 0.0});
  EXPECT_NE(before2[0].pose.x_m, pf2.particles()[0].pose.x_m);
}

TEST(ParticleFilter, DeterministicForASeed) {
  auto run = [](uint64_t seed) {
    ParticleFilter pf(TestOptions(seed), kMap);
    Rover rover(7, {30, 30, 0});
    for (int k = 0; k < 5; ++k) {
      pf.Predict(rover.Step(1.0, 0.1));
      EXPECT_TRUE(pf.Update(Bumps({rover.truth}, 2.0, 0.01)).ok());
    }
    return pf.particles();
  };
  const auto a = run(3), b = run(3), c = run(4);
  ASSERT_EQ(a.size(), b.size());
  bool all_equal = true, differs = false;
  for (size_t i = 0; i < a.size(); ++i) {
    all_equal = all_equal && a[i].pose.x_m == b[i].pose.x_m && a[i].pose.y_m == b[i].pose.y_m &&
                a[i].pose.heading_rad == b[i].pose.heading_rad && a[i].weight == b[i].weight;
    differs = differs || a[i].pose.x_m != c[i].pose.x_m;
  }
  EXPECT_TRUE(all_equal);
  EXPECT_TRUE(differs);
}

TEST(ParticleFilter, RejectsBadLikelihood) {
  ParticleFilter pf(TestOptions(1), kMap);
  const auto before = pf.particles();
  EXPECT_EQ(pf.Update([](const Pose2&) { return -1.0; }).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(pf.Update([](const Pose2&) { return std::nan(""); }).code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(pf.particles()[0].weight, before[0].weight);
  EXPECT_EQ(pf.Summary().step, 0);
}

TEST(ParticleFilter, LowVarianceResamplingKeepsTheSupportedParticles) {
  ParticleFilter::Options o;
  o.num_particles = 1000;
  o.alpha_slow = 0.0;  // No injection: resampling alone.
  ParticleFilter pf(o, kMap);
  // Only the particles in the left tenth of the map explain the observation.
  ASSERT_TRUE(pf.Update([](const Pose2& p) { return p.x_m < 6.0 ? 1.0 : 0.0; }).ok());
  EXPECT_TRUE(pf.Summary().resampled);
  EXPECT_LT(pf.Summary().effective_sample_size, 200.0);
  for (const Particle& p : pf.particles()) {
    EXPECT_LT(p.pose.x_m, 6.0);
    EXPECT_DOUBLE_EQ(p.weight, 1.0 / 1000);
  }
  // A flat likelihood keeps the ESS at n: no resampling, weights unchanged.
  ParticleFilter pf2(o, kMap);
  ASSERT_TRUE(pf2.Update([](const Pose2&) { return 0.3; }).ok());
  EXPECT_FALSE(pf2.Summary().resampled);
  EXPECT_NEAR(pf2.Summary().effective_sample_size, 1000.0, 1e-6);
}

TEST(ParticleFilter, InitializeInRegionStaysInTheDisc) {
  ParticleFilter pf(TestOptions(2), kMap);
  ASSERT_TRUE(pf.InitializeInRegion({20.0, 40.0, 3.0}).ok());
  for (const Particle& p : pf.particles()) {
    EXPECT_LE(std::hypot(p.pose.x_m - 20.0, p.pose.y_m - 40.0), 3.0 + 1e-9);
  }
  EXPECT_FALSE(pf.InitializeInRegion({20.0, 40.0, 0.0}).ok());
  EXPECT_FALSE(pf.InitializeGaussian({1, 1, 0}, -Eigen::Matrix3d::Identity()).ok());
}

TEST(ParticleFilter, FindModesSeparatesClustersAndIgnoresDiffuseMass) {
  std::vector<Particle> set;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0.0, 0.3);
  std::uniform_real_distribution<double> u(0.0, 60.0);
  auto add = [&](double x, double y, int count) {
    for (int i = 0; i < count; ++i) set.push_back({{x + n(rng), y + n(rng), 0.1 * n(rng)}, 1.0});
  };
  add(10, 10, 500);
  add(40, 15, 300);
  add(20, 50, 200);
  for (int i = 0; i < 1000; ++i) set.push_back({{u(rng), u(rng), 0.0}, 1.0});
  const auto modes = FindModes(set, 1.0, 2.0, 0.05);
  ASSERT_EQ(modes.size(), 3u);
  EXPECT_LT(PositionError(modes[0].mean, {10, 10, 0}), 0.2);
  EXPECT_LT(PositionError(modes[1].mean, {40, 15, 0}), 0.2);
  EXPECT_LT(PositionError(modes[2].mean, {20, 50, 0}), 0.2);
  EXPECT_NEAR(modes[0].mass, 0.25, 0.02);
  EXPECT_NEAR(modes[1].mass, 0.15, 0.02);
  EXPECT_NEAR(modes[0].covariance(0, 0), 0.09, 0.03);
  // Uniform particles have no mode.
  ParticleFilter pf(TestOptions(1), kMap);
  EXPECT_EQ(pf.Summary().num_modes, 0);
  EXPECT_FALSE(pf.Summary().converged);
}

// Feature-rich terrain: one place explains each observation. With the observation's pose
// suggestions the filter converges within 8 observations and then tracks within 0.5 m and 5 deg;
// without them (image similarity alone) it still converges, later.
void RunUniqueLikelihood(bool with_suggestions, int max_steps_to_converge) {
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    ParticleFilter pf(TestOptions(seed), kMap);
    Rover rover(seed + 100, {25, 30, 0.3});
    int converged_at = -1;
    int good = 0, after = 0;
    for (int k = 1; k <= 30; ++k) {
      pf.Predict(rover.Step(0.8, k % 10 < 5 ? 0.05 : -0.05));
      const auto hyps =
          with_suggestions ? Suggestions({rover.truth}) : std::vector<PoseHypothesis>{};
      ASSERT_TRUE(pf.Update(Bumps({rover.truth}, 2.0, 0.01), hyps).ok());
      const BeliefSummary& s = pf.Summary();
      if (s.converged && converged_at < 0) converged_at = k;
      if (converged_at > 0) {
        ++after;
        if (PositionError(s.mean, rover.truth) < 0.5 &&
            std::abs(WrapAngle(s.mean.heading_rad - rover.truth.heading_rad)) < 5 * kPi / 180) {
          ++good;
        }
        EXPECT_EQ(s.num_modes, 1) << "seed " << seed << " step " << k;
        EXPECT_GT(s.confidence, 0.5) << "seed " << seed << " step " << k;
      }
    }
    EXPECT_GT(converged_at, 0) << "seed " << seed;
    EXPECT_LE(converged_at, max_steps_to_converge) << "seed " << seed;
    EXPECT_GE(good, 0.95 * after) << "seed " << seed << ": " << good << " of " << after;
  }
}

TEST(ParticleFilter, ConvergesWithin8ObservationsWithPoseSuggestions) {
  RunUniqueLikelihood(true, 8);
}

TEST(ParticleFilter, ConvergesOnImageSimilarityAlone) { RunUniqueLikelihood(false, 20); }

TEST(ParticleFilter, AliasedLikelihoodStaysMultiModalAndNeverConvergesWrongly) {
  // Perceptual aliasing: for the first observations the terrain looks the same at four places
  // (the truth and three look-alikes 20 m away); then distinctive terrain appears.
  int converged_runs = 0;
  for (uint64_t seed = 1; seed <= 20; ++seed) {
    ParticleFilter pf(TestOptions(seed), kMap);
    Rover rover(seed + 200, {15, 15, 0.0});
    bool was_multimodal = false;
    for (int k = 1; k <= 20; ++k) {
      const OdometryIncrement u = rover.Step(0.6, 0.02);
      pf.Predict(u);
      std::vector<Pose2> places = {rover.truth};
      if (k <= 8) {
        for (const auto& [ox, oy] : {std::pair{20.0, 0.0}, {0.0, 20.0}, {20.0, 20.0}}) {
          places.push_back({rover.truth.x_m + ox, rover.truth.y_m + oy, rover.truth.heading_rad});
        }
      }
      ASSERT_TRUE(pf.Update(Bumps(places, 2.0, 0.01), Suggestions(places)).ok());
      const BeliefSummary& s = pf.Summary();
      if (k >= 4 && k <= 8) {
        EXPECT_FALSE(s.converged) << "seed " << seed << " step " << k;
        if (s.num_modes >= 3) was_multimodal = true;
      }
      if (s.converged) {
        EXPECT_LT(PositionError(s.mean, rover.truth), 3.0)
            << "converged at a wrong place, seed " << seed << " step " << k;
      }
    }
    EXPECT_TRUE(was_multimodal) << "seed " << seed;
    const BeliefSummary& s = pf.Summary();
    if (s.converged && PositionError(s.mean, rover.truth) < 0.5) ++converged_runs;
  }
  EXPECT_EQ(converged_runs, 20);
}

TEST(ParticleFilter, KidnappedRoverRecovers) {
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    ParticleFilter pf(TestOptions(seed), kMap);
    Rover rover(seed + 300, {15, 20, 0.0});
    for (int k = 1; k <= 12; ++k) {
      pf.Predict(rover.Step(0.7, 0.03));
      ASSERT_TRUE(pf.Update(Bumps({rover.truth}, 2.0, 0.01), Suggestions({rover.truth})).ok());
    }
    ASSERT_TRUE(pf.Summary().converged) << "seed " << seed;
    const double confidence_before = pf.Summary().confidence;
    // Teleport: the rover is carried 25 m away and turned, odometry reports an ordinary step.
    rover.truth = {42.0, 45.0, 2.0};
    int reconverged_after = -1;
    double injected = 0.0;
    for (int k = 1; k <= 25; ++k) {
      pf.Predict(rover.Step(0.7, 0.03));
      ASSERT_TRUE(pf.Update(Bumps({rover.truth}, 2.0, 0.01), Suggestions({rover.truth})).ok());
      const BeliefSummary& s = pf.Summary();
      if (k == 1) {
        EXPECT_LT(s.confidence, 0.2 * confidence_before) << "seed " << seed;
        EXPECT_FALSE(s.converged) << "seed " << seed;
      }
      if (k <= 3) injected += s.injection_fraction;
      if (reconverged_after < 0 && s.converged && PositionError(s.mean, rover.truth) < 0.5) {
        reconverged_after = k;
      }
    }
    EXPECT_GT(injected, 0.1) << "seed " << seed << ": random particles injected in 3 steps";
    EXPECT_GT(reconverged_after, 0) << "seed " << seed;
    EXPECT_LE(reconverged_after, 15) << "seed " << seed;
  }
}

// Image similarity alone: a coarse bump in position around the truth, nothing about the heading.
LikelihoodFunction PositionOnly(const Pose2& truth, double sigma_m) {
  return [=](const Pose2& p) {
    const double d2 = std::pow(p.x_m - truth.x_m, 2) + std::pow(p.y_m - truth.y_m, 2);
    return 0.01 + std::exp(-0.5 * d2 / (sigma_m * sigma_m));
  };
}

PoseMeasurement Measured(const Pose2& pose, double sigma_m, double sigma_rad) {
  PoseMeasurement m;
  m.pose = pose;
  m.covariance =
      Eigen::Vector3d(sigma_m * sigma_m, sigma_m * sigma_m, sigma_rad * sigma_rad).asDiagonal();
  return m;
}

// Issue 14 item 2: odometry whose heading is biased (+0.01 rad per step: 17 deg over the run)
// against an exact metric pose. The fused belief holds the measured heading; without the
// measurement it follows the odometry.
TEST(ParticleFilter, FusedPoseMeasurementHoldsTheHeadingAgainstBiasedOdometry) {
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    for (const bool fused : {true, false}) {
      ParticleFilter pf(TestOptions(seed), kMap);
      ASSERT_TRUE(
          pf.InitializeGaussian({20, 20, 0.5}, Eigen::Vector3d(1, 1, 0.04).asDiagonal()).ok());
      Rover rover(seed + 400, {20, 20, 0.5});
      double worst_rad = 0.0, sum_rad = 0.0;
      for (int k = 1; k <= 30; ++k) {
        OdometryIncrement u = rover.Step(0.2, 0.0);
        u.dheading_rad += 0.01;
        pf.Predict(u);
        const PoseMeasurement m = Measured(rover.truth, 0.03, 0.005);
        ASSERT_TRUE(pf.Update(PositionOnly(rover.truth, 1.0), {}, fused ? &m : nullptr).ok());
        EXPECT_EQ(pf.Summary().pose_applied, fused);
        if (k > 10) {
          worst_rad = std::max(worst_rad, std::abs(WrapAngle(pf.Summary().mean.heading_rad -
                                                             rover.truth.heading_rad)));
        }
      }
      if (fused) {
        // The measurement's own sigma is 0.29 deg; the odometry pulls 0.57 deg a step away.
        EXPECT_LT(sum_rad, 0.4 * kPi / 180) << "seed " << seed << ", mean of steps 11-30";
        EXPECT_LT(worst_rad, 1.0 * kPi / 180) << "seed " << seed;
        EXPECT_LT(PositionError(pf.Summary().mean, rover.truth), 0.05) << "seed " << seed;
      } else {
        EXPECT_GT(worst_rad, 5 * kPi / 180) << "seed " << seed << ": the odometry's bias shows";
      }
    }
  }
}

// A wrong metric pose (2 m and 30 deg off) far from a converged belief is gated out and changes
// nothing; a wrong pose that persists is taken after pose_gate_max_consecutive rejections.
TEST(ParticleFilter, WrongPoseFarFromAConvergedBeliefIsGatedOut) {
  ParticleFilter pf(TestOptions(7), kMap);
  Rover rover(7, {30, 30, 1.0});
  for (int k = 1; k <= 10; ++k) {
    pf.Predict(rover.Step(0.3, 0.02));
    const PoseMeasurement m = Measured(rover.truth, 0.03, 0.005);
    ASSERT_TRUE(pf.Update(Bumps({rover.truth}, 2.0, 0.01), Suggestions({rover.truth}), &m).ok());
  }
  ASSERT_TRUE(pf.Summary().converged);
  // A pose with no image-similarity evidence (empty likelihood: no strong map image) is not an
  // inconsistent observation: the belief stays converged and nothing is injected.
  for (int k = 1; k <= 3; ++k) {
    pf.Predict(rover.Step(0.3, 0.02));
    const PoseMeasurement m = Measured(rover.truth, 0.03, 0.005);
    ASSERT_TRUE(pf.Update(LikelihoodFunction(), {}, &m).ok());
    EXPECT_TRUE(pf.Summary().converged) << "update " << k;
    EXPECT_EQ(pf.Summary().injection_fraction, 0.0);
    EXPECT_LT(PositionError(pf.Summary().mean, rover.truth), 0.05);
  }
  const int max_gated = pf.options().pose_gate_max_consecutive;
  for (int k = 1; k <= max_gated + 1; ++k) {
    pf.Predict(rover.Step(0.3, 0.02));
    Pose2 wrong = rover.truth;
    wrong.x_m += 2.0;
    wrong.heading_rad += 0.5;
    const PoseMeasurement m = Measured(wrong, 0.03, 0.005);
    double d2 = 0.0;
    const bool gated = pf.GatesOut(m, &d2);
    EXPECT_GT(d2, pf.options().pose_gate_chi2);
    ASSERT_TRUE(pf.Update(Bumps({rover.truth}, 2.0, 0.01), {}, &m).ok());
    const BeliefSummary& s = pf.Summary();
    EXPECT_EQ(s.pose_gated, gated);
    if (k <= max_gated) {
      EXPECT_TRUE(s.pose_gated) << "update " << k;
      EXPECT_FALSE(s.pose_applied);
      EXPECT_LT(PositionError(s.mean, rover.truth), 0.15) << "update " << k;
      EXPECT_LT(std::abs(WrapAngle(s.mean.heading_rad - rover.truth.heading_rad)), 0.05);
    } else {
      EXPECT_FALSE(s.pose_gated) << "a persistent disagreement is taken";
      EXPECT_TRUE(s.pose_applied);
    }
  }
  // A right pose is not gated.
  pf.Predict(rover.Step(0.3, 0.02));
  double d2 = 0.0;
  EXPECT_FALSE(pf.GatesOut(Measured(rover.truth, 0.03, 0.005), &d2));
  // A covariance that is not positive definite is refused.
  PoseMeasurement bad = Measured(rover.truth, 0.03, 0.005);
  bad.covariance(2, 2) = -1.0;
  EXPECT_FALSE(pf.Update(PositionOnly(rover.truth, 2.0), {}, &bad).ok());
}

}  // namespace
}  // namespace localizer
}  // namespace helimap
