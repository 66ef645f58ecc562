// Robust 2-D alignment for the orbital check (papers/001, section 4): the closed-form similarity
// of Umeyama (IEEE PAMI 13(4), 1991, eqs. 40-42) with weights, and an ICP (Besl & McKay 1992)
// that alternates nearest-neighbour association with that closed form, made robust by trimming
// (only the closest `trim_fraction` of the pairs; Chetverikov et al. 2002) and Huber reweighting
// of the kept pairs.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "base/status.h"

namespace helimap::geomatch {

// x' = scale * R(angle) * x + t, a 2-D similarity.
struct Similarity2d {
  double scale = 1.0;                           // Dimensionless, > 0.
  double angle_rad = 0.0;                       // Counter-clockwise rotation.
  Eigen::Vector2d t = Eigen::Vector2d::Zero();  // Translation, in the points' units.

  Eigen::Matrix2d Rotation() const;
  Eigen::Vector2d Apply(const Eigen::Vector2d& x) const { return scale * (Rotation() * x) + t; }
  // this * other: first `other`, then this.
  Similarity2d Compose(const Similarity2d& other) const;
  Similarity2d Inverse() const;
};

// The weighted least-squares similarity (or rigid motion when !with_scale) mapping src onto dst.
// InvalidArgument for mismatched sizes, fewer than 2 pairs with positive weight, or coincident
// points. `weights` may be empty (all 1).
Expected<Similarity2d> UmeyamaSimilarity2d(const std::vector<Eigen::Vector2d>& src,
                                           const std::vector<Eigen::Vector2d>& dst,
                                           const std::vector<double>& weights, bool with_scale);

struct IcpOptions {
  int max_iterations = 50;         // ICP iterations; >= 1.
  double trim_fraction = 0.7;      // Share of closest pairs used per iteration; in (0, 1].
  double huber_delta = 1.0;        // Huber threshold on pair distance, points' units; > 0.
  double max_pair_distance = 1e9;  // Pairs farther apart are never used, points' units; > 0.
  bool estimate_scale = true;      // Similarity (true) or rigid motion (false).
  double convergence = 1e-6;       // Stop when the update moves points less than this; >= 0.
  Status Check() const;
};

struct IcpResult {
  Similarity2d transform;  // Maps source onto target (includes the initial guess).
  int iterations = 0;
  int pairs_used = 0;  // Pairs in the last iteration.
  double rms = 0.0;    // RMS distance of the used pairs after the last update.
  bool converged = false;
};

// Aligns `source` to `target` starting at `initial`. InvalidArgument for bad options or fewer
// than 3 points in either set; FailedPrecondition when too few pairs remain.
Expected<IcpResult> RobustIcp2d(const std::vector<Eigen::Vector2d>& source,
                                const std::vector<Eigen::Vector2d>& target,
                                const Similarity2d& initial, const IcpOptions& options);

}  // namespace helimap::geomatch
