#include "mapbuilder/geo_registration.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/SVD>
#include <GeographicLib/Geocentric.hpp>
#include <GeographicLib/LocalCartesian.hpp>
#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <random>

#include "base/random.h"

namespace helimap {
namespace geo {

Ellipsoid Ellipsoid::Wgs84() { return Ellipsoid{}; }

Ellipsoid Ellipsoid::Mars() {
  Ellipsoid e;
  e.name = "Mars";
  e.a_m = 3396190.0;
  e.f = (3396190.0 - 3376200.0) / 3396190.0;
  return e;
}

Expected<Ellipsoid> Ellipsoid::FromName(const std::string& name) {
  std::string lower;
  for (char c : name)
    lower.push_back(static_cast<char>(std::tolower(static_cast<unsigned char>(c))));
  if (lower == "wgs84" || lower == "wgs-84" || lower == "earth") return Wgs84();
  if (lower == "mars" || lower == "iau2000-mars") return Mars();
  return Status::InvalidArgument("unknown ellipsoid '" + name + "' (use WGS84 or Mars)");
}

Status Ellipsoid::Check() const {
  if (!(a_m > 0.0) || !std::isfinite(a_m)) {
    return Status::InvalidArgument("ellipsoid " + name + ": a_m must be positive");
  }
  if (!(f >= 0.0 && f < 1.0)) {
    return Status::InvalidArgument("ellipsoid " + name + ": f must be in [0, 1)");
  }
  return Status::Ok();
}

struct EnuConverter::Impl {
  GeographicLib::Geocentric earth;
  GeographicLib::LocalCartesian local;
  Impl(double a, double f, const Geodetic& o)
      : earth(a, f), local(o.lat_deg, o.lon_deg, o.alt_m, earth) {}
};

Expected<EnuConverter> EnuConverter::Create(const Ellipsoid& ellipsoid, const Geodetic& origin) {
  HELIMAP_RETURN_IF_ERROR(ellipsoid.Check());
  if (!(origin.lat_deg >= -90.0 && origin.lat_deg <= 90.0) || !std::isfinite(origin.lon_deg) ||
      !std::isfinite(origin.alt_m)) {
    return Status::InvalidArgument("ENU origin: latitude must be in [-90, 90] and finite");
  }
  EnuConverter c;
  c.ellipsoid_ = ellipsoid;
  c.origin_ = origin;
  try {
    c.impl_ = std::make_shared<const Impl>(ellipsoid.a_m, ellipsoid.f, origin);
  } catch (const std::exception& e) {
    return Status::InvalidArgument(std::string("ENU origin: ") + e.what());
  }
  return c;
}

Eigen::Vector3d EnuConverter::ToEnu(const Geodetic& p) const {
  double x = 0, y = 0, z = 0;
  impl_->local.Forward(p.lat_deg, p.lon_deg, p.alt_m, x, y, z);
  return {x, y, z};
}

Geodetic EnuConverter::FromEnu(const Eigen::Vector3d& enu) const {
  Geodetic g;
  impl_->local.Reverse(enu.x(), enu.y(), enu.z(), g.lat_deg, g.lon_deg, g.alt_m);
  return g;
}

Sim3 Sim3::Inverse() const {
  Sim3 inv;
  inv.scale = 1.0 / scale;
  inv.rotation = rotation.conjugate();
  inv.translation = -(inv.scale * (inv.rotation * translation));
  return inv;
}

Sim3 Sim3::operator*(const Sim3& o) const {
  Sim3 r;
  r.scale = scale * o.scale;
  r.rotation = (rotation * o.rotation).normalized();
  r.translation = scale * (rotation * o.translation) + translation;
  return r;
}

void Sim3::TransformPose(Eigen::Quaterniond* q, Eigen::Vector3d* t) const {
  const Eigen::Matrix3d r_cam = q->toRotationMatrix();
  const Eigen::Vector3d centre = -r_cam.transpose() * *t;
  const Eigen::Vector3d new_centre = Apply(centre);
  const Eigen::Matrix3d new_r = r_cam * rotation.toRotationMatrix().transpose();
  *q = Eigen::Quaterniond(new_r).normalized();
  *t = -new_r * new_centre;
}

namespace {

bool Collinear(const std::vector<Eigen::Vector3d>& pts) {
  if (pts.size() < 3) return true;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : pts) cov += (p - mean) * (p - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
  const Eigen::Vector3d ev = es.eigenvalues();  // Ascending.
  return ev(2) <= 0.0 || ev(1) < 1e-10 * ev(2);
}

// Residual of one correspondence for the refinement: s * R(aa) * src + t - dst, with s = exp(ls).
struct Sim3Residual {
  Sim3Residual(const Eigen::Vector3d& s, const Eigen::Vector3d& d, double wz)
      : src(s), dst(d), weight_z(wz) {}
  template <typename T>
  bool operator()(const T* const log_scale, const T* const angle_axis, const T* const trans,
                  T* residual) const {
    const T p[3] = {T(src.x()), T(src.y()), T(src.z())};
    T rp[3];
    ceres::AngleAxisRotatePoint(angle_axis, p, rp);
    const T s = ceres::exp(log_scale[0]);
    for (int k = 0; k < 3; ++k) residual[k] = s * rp[k] + trans[k] - T(dst(k));
    residual[2] *= T(weight_z);
    return true;
  }
  Eigen::Vector3d src, dst;
  double weight_z = 1.0;
};

// Residual of the levelled refinement: s * Rz(yaw) * levelled_src + t - dst; the tilt stays the
// one of the source's own ground plane (GPS cannot tell it better than the landmarks do).
struct YawSim3Residual {
  YawSim3Residual(const Eigen::Vector3d& s, const Eigen::Vector3d& d, double wz)
      : src(s), dst(d), weight_z(wz) {}
  template <typename T>
  bool operator()(const T* const log_scale, const T* const yaw, const T* const trans,
                  T* residual) const {
    const T s = ceres::exp(log_scale[0]);
    const T c = ceres::cos(yaw[0]), sn = ceres::sin(yaw[0]);
    const T x = c * T(src.x()) - sn * T(src.y());
    const T y = sn * T(src.x()) + c * T(src.y());
    residual[0] = s * x + trans[0] - T(dst.x());
    residual[1] = s * y + trans[1] - T(dst.y());
    residual[2] = T(weight_z) * (s * T(src.z()) + trans[2] - T(dst.z()));
    return true;
  }
  Eigen::Vector3d src, dst;
  double weight_z = 1.0;
};

}  // namespace

Expected<Sim3> EstimateSim3Umeyama(const std::vector<Eigen::Vector3d>& src,
                                   const std::vector<Eigen::Vector3d>& dst) {
  if (src.size() != dst.size()) {
    return Status::InvalidArgument("Sim3: point sets differ in size");
  }
  if (src.size() < 3 || Collinear(src) || Collinear(dst)) {
    return Status::FailedPrecondition(
        "Sim3: need at least 3 non-collinear correspondences (camera centres along a line cannot "
        "fix the rotation about that line)");
  }
  Eigen::Matrix3Xd a(3, src.size()), b(3, dst.size());
  for (size_t i = 0; i < src.size(); ++i) {
    a.col(static_cast<Eigen::Index>(i)) = src[i];
    b.col(static_cast<Eigen::Index>(i)) = dst[i];
  }
  const Eigen::Matrix4d m = Eigen::umeyama(a, b, true);
  Sim3 s;
  const Eigen::Matrix3d sr = m.topLeftCorner<3, 3>();
  s.scale = std::cbrt(sr.determinant());
  if (!(s.scale > 0.0) || !std::isfinite(s.scale)) {
    return Status::FailedPrecondition("Sim3: degenerate configuration (zero scale)");
  }
  s.rotation = Eigen::Quaterniond(sr / s.scale).normalized();
  s.translation = m.topRightCorner<3, 1>();
  return s;
}

Status Sim3RobustOptions::Check() const {
  if (!(inlier_threshold_m > 0.0)) {
    return Status::InvalidArgument("Sim3RobustOptions.inlier_threshold_m must be positive");
  }
  if (max_iterations < 1) {
    return Status::InvalidArgument("Sim3RobustOptions.max_iterations must be >= 1");
  }
  if (!(confidence > 0.0 && confidence < 1.0)) {
    return Status::InvalidArgument("Sim3RobustOptions.confidence must be in (0, 1)");
  }
  if (!(huber_scale_m > 0.0)) {
    return Status::InvalidArgument("Sim3RobustOptions.huber_scale_m must be positive");
  }
  if (!(vertical_weight > 0.0 && vertical_weight <= 1.0)) {
    return Status::InvalidArgument("Sim3RobustOptions.vertical_weight must be in (0, 1]");
  }
  return Status::Ok();
}

Expected<Sim3RobustResult> EstimateSim3Robust(const std::vector<Eigen::Vector3d>& src,
                                              const std::vector<Eigen::Vector3d>& dst,
                                              const Sim3RobustOptions& options,
                                              const Eigen::Vector3d* src_up) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  if (src.size() != dst.size()) return Status::InvalidArgument("Sim3: point sets differ in size");
  const size_t n = src.size();
  if (n < 3) {
    return Status::FailedPrecondition("Sim3: " + std::to_string(n) +
                                      " correspondences, need at least 3");
  }
  const double thr2 = options.inlier_threshold_m * options.inlier_threshold_m;
  auto count_inliers = [&](const Sim3& s, std::vector<bool>* mask) {
    int count = 0;
    if (mask) mask->assign(n, false);
    for (size_t i = 0; i < n; ++i) {
      if ((s.Apply(src[i]) - dst[i]).squaredNorm() <= thr2) {
        ++count;
        if (mask) (*mask)[i] = true;
      }
    }
    return count;
  };

  Sim3 best;
  int best_count = -1;
  if (n > std::numeric_limits<uint32_t>::max()) {
    return Status::InvalidArgument("Sim3: too many correspondences");
  }
  std::mt19937 rng(options.seed);
  // Not std::uniform_int_distribution, whose numbers differ between standard libraries.
  auto pick = [&rng, n]() -> size_t { return UniformIndex(&rng, static_cast<uint32_t>(n)); };
  int iterations_needed = options.max_iterations;
  const bool horizontal = src_up != nullptr && src_up->norm() > 0.0;
  if (horizontal) {
    // Level the source, then solve rotation about z + scale + x/y translation from 2 pairs as a
    // complex ratio (d_j - d_i) / (s_j - s_i); the height offset is the median over inliers.
    const Eigen::Quaterniond level =
        Eigen::Quaterniond::FromTwoVectors(src_up->normalized(), Eigen::Vector3d::UnitZ());
    std::vector<Eigen::Vector3d> lsrc;
    for (const auto& p : src) lsrc.push_back(level * p);
    auto horizontal_count = [&](const Sim3& sim, std::vector<bool>* mask) {
      int count = 0;
      if (mask) mask->assign(n, false);
      for (size_t i = 0; i < n; ++i) {
        if ((sim.Apply(src[i]) - dst[i]).head<2>().squaredNorm() <= thr2) {
          ++count;
          if (mask) (*mask)[i] = true;
        }
      }
      return count;
    };
    for (int it = 0; it < options.max_iterations && it < iterations_needed; ++it) {
      const size_t i0 = pick(), i1 = pick();
      if (i0 == i1) continue;
      const std::complex<double> s0(lsrc[i0].x(), lsrc[i0].y()), s1(lsrc[i1].x(), lsrc[i1].y());
      const std::complex<double> d0(dst[i0].x(), dst[i0].y()), d1(dst[i1].x(), dst[i1].y());
      if (std::abs(s1 - s0) < 1e-12) continue;
      const std::complex<double> z = (d1 - d0) / (s1 - s0);
      const double scale = std::abs(z);
      if (!(scale > 0.0) || !std::isfinite(scale)) continue;
      Sim3 sim;
      sim.scale = scale;
      sim.rotation =
          Eigen::Quaterniond(Eigen::AngleAxisd(std::arg(z), Eigen::Vector3d::UnitZ())) * level;
      const std::complex<double> txy = d0 - z * s0;
      sim.translation = Eigen::Vector3d(txy.real(), txy.imag(), 0.0);
      std::vector<bool> mask;
      const int c = horizontal_count(sim, &mask);
      if (c > best_count) {
        std::vector<double> dz;
        for (size_t i = 0; i < n; ++i) {
          if (mask[i]) dz.push_back(dst[i].z() - sim.Apply(src[i]).z());
        }
        std::nth_element(dz.begin(), dz.begin() + static_cast<long>(dz.size() / 2), dz.end());
        sim.translation.z() = dz[dz.size() / 2];
        best_count = c;
        best = sim;
        const double w = static_cast<double>(c) / static_cast<double>(n);
        const double p_fail = 1.0 - w * w;
        iterations_needed =
            p_fail <= 1e-12 ? it + 1
                            : static_cast<int>(
                                  std::ceil(std::log(1.0 - options.confidence) / std::log(p_fail)));
      }
    }
    if (best_count < 3) {
      return Status::FailedPrecondition("Sim3: no 3 correspondences agree horizontally within " +
                                        std::to_string(options.inlier_threshold_m) + " m");
    }
  } else {
    for (int it = 0; it < options.max_iterations && it < iterations_needed; ++it) {
      size_t i0 = pick(), i1 = pick(), i2 = pick();
      if (n == 3) {
        i0 = 0;
        i1 = 1;
        i2 = 2;
      }
      if (i0 == i1 || i1 == i2 || i0 == i2) continue;
      auto s = EstimateSim3Umeyama({src[i0], src[i1], src[i2]}, {dst[i0], dst[i1], dst[i2]});
      if (!s.ok()) continue;
      const int c = count_inliers(*s, nullptr);
      if (c > best_count) {
        best_count = c;
        best = *s;
        const double w = static_cast<double>(c) / static_cast<double>(n);
        const double p_fail = 1.0 - w * w * w;
        if (p_fail <= 1e-12) {
          iterations_needed = it + 1;
        } else {
          iterations_needed =
              static_cast<int>(std::ceil(std::log(1.0 - options.confidence) / std::log(p_fail)));
        }
      }
      if (n == 3) break;
    }
    if (best_count < 3) {
      return Status::FailedPrecondition(
          "Sim3: no 3 correspondences agree within " + std::to_string(options.inlier_threshold_m) +
          " m (collinear flight line, or GPS tags unrelated to the images?)");
    }
  }
  // Least squares on the RANSAC inliers, then a robust refinement on all pairs.
  std::vector<bool> mask;
  count_inliers(best, &mask);
  if (!horizontal) {
    std::vector<Eigen::Vector3d> a, b;
    for (size_t i = 0; i < n; ++i) {
      if (mask[i]) {
        a.push_back(src[i]);
        b.push_back(dst[i]);
      }
    }
    auto s = EstimateSim3Umeyama(a, b);
    if (s.ok() && count_inliers(*s, nullptr) >= best_count) best = *s;
  }
  if (options.refine && horizontal) {
    const Eigen::Quaterniond level =
        Eigen::Quaterniond::FromTwoVectors(src_up->normalized(), Eigen::Vector3d::UnitZ());
    // best.rotation = Rz(yaw) * level.
    const Eigen::Quaterniond rz = best.rotation * level.conjugate();
    const Eigen::Vector3d xaxis = rz * Eigen::Vector3d::UnitX();
    double yaw = std::atan2(xaxis.y(), xaxis.x());
    double log_scale = std::log(best.scale);
    double trans[3] = {best.translation.x(), best.translation.y(), best.translation.z()};
    ceres::Problem problem;
    for (size_t i = 0; i < n; ++i) {
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<YawSim3Residual, 3, 1, 1, 3>(
              new YawSim3Residual(level * src[i], dst[i], options.vertical_weight)),
          new ceres::HuberLoss(options.huber_scale_m), &log_scale, &yaw, trans);
    }
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_QR;
    so.max_num_iterations = 100;
    so.logging_type = ceres::SILENT;
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    if (summary.IsSolutionUsable()) {
      best.scale = std::exp(log_scale);
      best.rotation = (Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ())) * level)
                          .normalized();
      best.translation = Eigen::Vector3d(trans[0], trans[1], trans[2]);
    }
  } else if (options.refine) {
    double log_scale = std::log(best.scale);
    Eigen::AngleAxisd aa(best.rotation);
    double angle_axis[3] = {aa.axis().x() * aa.angle(), aa.axis().y() * aa.angle(),
                            aa.axis().z() * aa.angle()};
    double trans[3] = {best.translation.x(), best.translation.y(), best.translation.z()};
    ceres::Problem problem;
    for (size_t i = 0; i < n; ++i) {
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<Sim3Residual, 3, 1, 3, 3>(
              new Sim3Residual(src[i], dst[i], horizontal ? options.vertical_weight : 1.0)),
          new ceres::HuberLoss(options.huber_scale_m), &log_scale, angle_axis, trans);
    }
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_QR;
    so.max_num_iterations = 100;
    so.logging_type = ceres::SILENT;
    so.minimizer_progress_to_stdout = false;
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    if (summary.IsSolutionUsable()) {
      Sim3 refined;
      refined.scale = std::exp(log_scale);
      const Eigen::Vector3d v(angle_axis[0], angle_axis[1], angle_axis[2]);
      const double angle = v.norm();
      refined.rotation = angle > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, v / angle))
                                   : Eigen::Quaterniond::Identity();
      refined.translation = Eigen::Vector3d(trans[0], trans[1], trans[2]);
      best = refined;
    }
  }
  Sim3RobustResult result;
  result.dst_from_src = best;
  result.residuals_m.resize(n);
  result.inliers.resize(n);
  double sum_in = 0.0, sum_all = 0.0, sum_h = 0.0, sum_v = 0.0;
  const double wz = horizontal ? options.vertical_weight : 1.0;
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d e = best.Apply(src[i]) - dst[i];
    const double r = e.norm();
    result.residuals_m[i] = r;
    sum_h += e.head<2>().squaredNorm();
    sum_v += e.z() * e.z();
    result.inliers[i] = std::hypot(e.head<2>().norm(), wz * e.z()) <= options.inlier_threshold_m;
    sum_all += r * r;
    if (result.inliers[i]) {
      ++result.num_inliers;
      sum_in += r * r;
    }
  }
  result.rms_all_m = std::sqrt(sum_all / static_cast<double>(n));
  result.rms_horizontal_m = std::sqrt(sum_h / static_cast<double>(n));
  result.rms_vertical_m = std::sqrt(sum_v / static_cast<double>(n));
  result.rms_inliers_m =
      result.num_inliers > 0 ? std::sqrt(sum_in / static_cast<double>(result.num_inliers)) : 0.0;
  if (result.num_inliers < 3) {
    return Status::FailedPrecondition("Sim3: refinement left fewer than 3 inliers");
  }
  return result;
}

Eigen::Vector3d EstimateUpDirection(const std::vector<Eigen::Vector3d>& optical_axes,
                                    const std::vector<Eigen::Vector3d>& points) {
  Eigen::Vector3d mean_axis = Eigen::Vector3d::Zero();
  for (const auto& a : optical_axes) mean_axis += a.normalized();
  if (mean_axis.norm() < 1e-9) return Eigen::Vector3d::Zero();
  Eigen::Vector3d up = -mean_axis.normalized();
  if (points.size() >= 10) {
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    for (const auto& p : points) centroid += p;
    centroid /= static_cast<double>(points.size());
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (const auto& p : points) cov += (p - centroid) * (p - centroid).transpose();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
    Eigen::Vector3d normal = es.eigenvectors().col(0);
    if (normal.dot(up) < 0) normal = -normal;
    if (es.eigenvalues()(0) < 0.25 * es.eigenvalues()(1) && normal.dot(up) > std::cos(0.6)) {
      up = normal.normalized();
    }
  }
  return up;
}

Expected<Sim3> GravityAlignAndScale(const std::vector<Eigen::Vector3d>& camera_centres,
                                    const std::vector<Eigen::Vector3d>& optical_axes,
                                    const std::vector<Eigen::Vector3d>& points,
                                    const MetricScaleHint& hint) {
  if (camera_centres.size() < 2 || optical_axes.size() != camera_centres.size()) {
    return Status::FailedPrecondition("gravity alignment needs at least 2 registered cameras");
  }
  if (hint.kind != MetricScaleHint::Kind::kNone && !(hint.value_m > 0.0)) {
    return Status::InvalidArgument("metric scale hint: value_m must be positive");
  }
  Eigen::Vector3d mean_axis = Eigen::Vector3d::Zero();
  for (const auto& a : optical_axes) mean_axis += a.normalized();
  if (mean_axis.norm() < 1e-9) {
    return Status::FailedPrecondition("gravity alignment: optical axes cancel out (not nadir)");
  }
  Eigen::Vector3d up = -mean_axis.normalized();

  // Refine "up" with the normal of a ground plane fitted to the landmarks (a nadir survey looks at
  // roughly flat ground; the plane normal is a better vertical than the mean axis, which tilts
  // with the flight's systematic pitch).
  Eigen::Vector3d ground_centroid = Eigen::Vector3d::Zero();
  bool have_plane = false;
  if (points.size() >= 10) {
    for (const auto& p : points) ground_centroid += p;
    ground_centroid /= static_cast<double>(points.size());
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (const auto& p : points) cov += (p - ground_centroid) * (p - ground_centroid).transpose();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
    Eigen::Vector3d normal = es.eigenvectors().col(0);
    if (normal.dot(up) < 0) normal = -normal;
    // Only trust the plane when it is clearly flat and not far from the viewing direction.
    if (es.eigenvalues()(0) < 0.25 * es.eigenvalues()(1) && normal.dot(up) > std::cos(0.6)) {
      up = normal;
      have_plane = true;
    }
  }
  const Eigen::Quaterniond r = Eigen::Quaterniond::FromTwoVectors(up, Eigen::Vector3d::UnitZ());

  Eigen::Vector3d cam_mean = Eigen::Vector3d::Zero();
  for (const auto& c : camera_centres) cam_mean += c;
  cam_mean /= static_cast<double>(camera_centres.size());

  // Height of each camera above the ground plane, in model units.
  std::vector<double> heights;
  const Eigen::Vector3d ground_ref = have_plane ? ground_centroid : Eigen::Vector3d::Zero();
  for (const auto& c : camera_centres) heights.push_back(up.dot(c - ground_ref));
  std::nth_element(heights.begin(), heights.begin() + static_cast<long>(heights.size() / 2),
                   heights.end());
  const double median_height = heights[heights.size() / 2];

  double scale = 1.0;
  if (hint.kind == MetricScaleHint::Kind::kFlyingHeight) {
    if (!have_plane || !(median_height > 0.0)) {
      return Status::FailedPrecondition(
          "metric scale from flying height: no ground plane could be fitted to the landmarks");
    }
    scale = hint.value_m / median_height;
  } else if (hint.kind == MetricScaleHint::Kind::kBaseline) {
    const double baseline = (camera_centres.back() - camera_centres.front()).norm();
    if (!(baseline > 0.0)) {
      return Status::FailedPrecondition(
          "metric scale from baseline: first and last camera coincide");
    }
    scale = hint.value_m / baseline;
  }
  Sim3 s;
  s.scale = scale;
  s.rotation = r;
  // Centre x, y on the cameras and put the ground plane at z = 0 when known.
  Eigen::Vector3d origin = cam_mean;
  if (have_plane) origin -= up * up.dot(cam_mean - ground_centroid);
  s.translation = -(scale * (r * origin));
  return s;
}

}  // namespace geo
}  // namespace helimap
