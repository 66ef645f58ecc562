#include "geomatch/icp2d.h"

#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <numeric>

namespace helimap::geomatch {

Eigen::Matrix2d Similarity2d::Rotation() const {
  const double c = std::cos(angle_rad), s = std::sin(angle_rad);
  Eigen::Matrix2d r;
  r << c, -s, s, c;
  return r;
}

Similarity2d Similarity2d::Compose(const Similarity2d& o) const {
  Similarity2d r;
  r.scale = scale * o.scale;
  r.angle_rad = std::remainder(angle_rad + o.angle_rad, 2.0 * M_PI);
  r.t = scale * (Rotation() * o.t) + t;
  return r;
}

Similarity2d Similarity2d::Inverse() const {
  Similarity2d r;
  r.scale = 1.0 / scale;
  r.angle_rad = -angle_rad;
  r.t = -(r.scale * (r.Rotation() * t));
  return r;
}

Expected<Similarity2d> UmeyamaSimilarity2d(const std::vector<Eigen::Vector2d>& src,
                                           const std::vector<Eigen::Vector2d>& dst,
                                           const std::vector<double>& weights, bool with_scale) {
  if (src.size() != dst.size() || (!weights.empty() && weights.size() != src.size())) {
    return Status::InvalidArgument("Umeyama: point and weight counts differ");
  }
  double wsum = 0.0;
  int positive = 0;
  Eigen::Vector2d ms = Eigen::Vector2d::Zero(), md = Eigen::Vector2d::Zero();
  for (size_t i = 0; i < src.size(); ++i) {
    const double w = weights.empty() ? 1.0 : weights[i];
    if (!(w > 0.0)) continue;
    ++positive;
    wsum += w;
    ms += w * src[i];
    md += w * dst[i];
  }
  if (positive < 2) return Status::InvalidArgument("Umeyama: fewer than 2 weighted pairs");
  ms /= wsum;
  md /= wsum;
  Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
  double var_s = 0.0;
  for (size_t i = 0; i < src.size(); ++i) {
    const double w = weights.empty() ? 1.0 : weights[i];
    if (!(w > 0.0)) continue;
    cov += w * (dst[i] - md) * (src[i] - ms).transpose();
    var_s += w * (src[i] - ms).squaredNorm();
  }
  cov /= wsum;
  var_s /= wsum;
  if (!(var_s > 1e-18)) return Status::InvalidArgument("Umeyama: coincident source points");
  // Umeyama eq. 39-42: R = U S V^T with S = diag(1, sign(det U det V)), c = tr(D S) / var_s.
  Eigen::JacobiSVD<Eigen::Matrix2d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix2d s = Eigen::Matrix2d::Identity();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) s(1, 1) = -1;
  const Eigen::Matrix2d r = svd.matrixU() * s * svd.matrixV().transpose();
  Similarity2d out;
  out.scale = with_scale ? (svd.singularValues().asDiagonal() * s).trace() / var_s : 1.0;
  if (!(out.scale > 0.0)) return Status::InvalidArgument("Umeyama: degenerate configuration");
  out.angle_rad = std::atan2(r(1, 0), r(0, 0));
  out.t = md - out.scale * (r * ms);
  return out;
}

Status IcpOptions::Check() const {
  if (max_iterations < 1) return Status::InvalidArgument("IcpOptions.max_iterations must be >= 1");
  if (!(trim_fraction > 0.0 && trim_fraction <= 1.0)) {
    return Status::InvalidArgument("IcpOptions.trim_fraction must be in (0, 1]");
  }
  if (!(huber_delta > 0.0)) return Status::InvalidArgument("IcpOptions.huber_delta must be > 0");
  if (!(max_pair_distance > 0.0)) {
    return Status::InvalidArgument("IcpOptions.max_pair_distance must be > 0");
  }
  if (!(convergence >= 0.0)) return Status::InvalidArgument("IcpOptions.convergence must be >= 0");
  return Status::Ok();
}

Expected<IcpResult> RobustIcp2d(const std::vector<Eigen::Vector2d>& source,
                                const std::vector<Eigen::Vector2d>& target,
                                const Similarity2d& initial, const IcpOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  if (source.size() < 3 || target.size() < 3) {
    return Status::InvalidArgument("ICP: need at least 3 source and 3 target points");
  }
  IcpResult result;
  result.transform = initial;
  for (int it = 0; it < options.max_iterations; ++it) {
    result.iterations = it + 1;
    // Nearest target of every transformed source point (brute force: the sets are small).
    struct Pair {
      int s, t;
      double d;
    };
    std::vector<Pair> pairs;
    for (size_t i = 0; i < source.size(); ++i) {
      const Eigen::Vector2d p = result.transform.Apply(source[i]);
      int best = -1;
      double bd = options.max_pair_distance * options.max_pair_distance;
      for (size_t j = 0; j < target.size(); ++j) {
        const double d = (target[j] - p).squaredNorm();
        if (d <= bd) {
          bd = d;
          best = static_cast<int>(j);
        }
      }
      if (best >= 0) pairs.push_back({static_cast<int>(i), best, std::sqrt(bd)});
    }
    std::stable_sort(pairs.begin(), pairs.end(),
                     [](const Pair& a, const Pair& b) { return a.d < b.d; });
    const size_t keep =
        std::max<size_t>(3, static_cast<size_t>(std::ceil(options.trim_fraction * pairs.size())));
    if (pairs.size() < 3) return Status::FailedPrecondition("ICP: fewer than 3 pairs in range");
    pairs.resize(std::min(keep, pairs.size()));
    std::vector<Eigen::Vector2d> src, dst;
    std::vector<double> w;
    for (const Pair& p : pairs) {
      src.push_back(result.transform.Apply(source[p.s]));
      dst.push_back(target[p.t]);
      w.push_back(p.d <= options.huber_delta ? 1.0 : options.huber_delta / p.d);
    }
    HELIMAP_ASSIGN_OR_RETURN(Similarity2d update,
                             UmeyamaSimilarity2d(src, dst, w, options.estimate_scale));
    double moved = 0.0, sq = 0.0;
    for (size_t k = 0; k < src.size(); ++k) {
      const Eigen::Vector2d q = update.Apply(src[k]);
      moved = std::max(moved, (q - src[k]).norm());
      sq += (q - dst[k]).squaredNorm();
    }
    result.transform = update.Compose(result.transform);
    result.pairs_used = static_cast<int>(src.size());
    result.rms = std::sqrt(sq / src.size());
    if (moved <= options.convergence) {
      result.converged = true;
      break;
    }
  }
  return result;
}

}  // namespace helimap::geomatch
