// Geo-registration: from geodetic GPS tags to a local metric frame, and the similarity transform
// that puts an SfM reconstruction into it.
//
// An SfM model has an arbitrary origin, orientation and scale. When the images carry GPS tags, the
// camera centres of the model (c_i) and the GPS positions converted to a local East-North-Up frame
// (g_i) are related by a similarity g_i = s * R * c_i + t. We estimate it robustly:
//
//   1. RANSAC over minimal sets of 3 correspondences, each solved in closed form with Umeyama's
//      method (S. Umeyama, "Least-squares estimation of transformation parameters between two point
//      patterns", PAMI 1991, eq. 40-42), scoring by the number of centres within a threshold;
//   2. a Ceres refinement of (log s, R, t) over all correspondences with a robust (Huber) loss, so
//      that a few metres of consumer-GPS noise average out and a wild fix does not pull the map.
//
// The ENU frame is GeographicLib::LocalCartesian over a GeographicLib::Geocentric built from the
// chosen ellipsoid (WGS84 for Earth, the IAU Mars ellipsoid for Mars; any a, f can be given), with
// its origin at a given geodetic point. Without GPS, GravityAlignAndScale() rotates a nadir survey
// so that +z points up (opposite to the mean viewing direction) and scales it by a known flying
// height above the fitted ground plane or a known baseline.
//
// This header is shared: the tiler and localizer may use it (it depends on Eigen, Ceres and
// GeographicLib only, not on COLMAP or the rest of the map builder).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <memory>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace geo {

// A reference ellipsoid: equatorial radius `a_m` (metres) and flattening `f` (dimensionless).
struct Ellipsoid {
  std::string name = "WGS84";      // Human-readable name, stored in reports and packages.
  double a_m = 6378137.0;          // Equatorial radius, metres.
  double f = 1.0 / 298.257223563;  // Flattening (a - b) / a.

  static Ellipsoid Wgs84();
  // IAU 2000 Mars ellipsoid: a = 3396.19 km, b = 3376.20 km.
  static Ellipsoid Mars();
  // "WGS84"/"wgs84"/"earth" or "Mars"/"mars" (case-insensitive); InvalidArgument otherwise.
  static Expected<Ellipsoid> FromName(const std::string& name);
  // Rejects a non-positive radius or a flattening outside [0, 1).
  Status Check() const;
};

// A geodetic position: latitude and longitude in degrees, height above the ellipsoid in metres.
struct Geodetic {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_m = 0.0;
};

// Converts between geodetic coordinates and a local East-North-Up frame (metres) whose origin is
// a given geodetic point. Copyable; thread-safe for concurrent conversions.
class EnuConverter {
 public:
  // Fails with InvalidArgument on a bad ellipsoid or an origin latitude outside [-90, 90].
  static Expected<EnuConverter> Create(const Ellipsoid& ellipsoid, const Geodetic& origin);

  // ENU (x east, y north, z up, metres) of a geodetic point.
  Eigen::Vector3d ToEnu(const Geodetic& point) const;
  // Geodetic point of an ENU position.
  Geodetic FromEnu(const Eigen::Vector3d& enu) const;

  const Ellipsoid& ellipsoid() const { return ellipsoid_; }
  const Geodetic& origin() const { return origin_; }

 private:
  struct Impl;
  EnuConverter() = default;
  Ellipsoid ellipsoid_;
  Geodetic origin_;
  std::shared_ptr<const Impl> impl_;
};

// A similarity transform y = scale * R(rotation) * x + translation (named b_from_a by users).
struct Sim3 {
  double scale = 1.0;
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // Unit quaternion.
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Eigen::Vector3d Apply(const Eigen::Vector3d& x) const {
    return scale * (rotation * x) + translation;
  }
  Sim3 Inverse() const;
  // (this * other)(x) = this(other(x)).
  Sim3 operator*(const Sim3& other) const;
  // Maps a camera pose cam_from_world (q, t) in the source frame to the pose in the target frame,
  // keeping metric consistency: the new centre is Apply(old centre), the new rotation R R_s^T.
  void TransformPose(Eigen::Quaterniond* cam_from_world_q, Eigen::Vector3d* cam_from_world_t) const;
};

// Closed-form least-squares similarity (Umeyama 1991) with dst_i ~ Apply(src_i). Needs at least 3
// non-collinear pairs of equal count; FailedPrecondition otherwise.
Expected<Sim3> EstimateSim3Umeyama(const std::vector<Eigen::Vector3d>& src,
                                   const std::vector<Eigen::Vector3d>& dst);

// Options of the robust similarity estimate.
struct Sim3RobustOptions {
  double inlier_threshold_m = 5.0;  // RANSAC inlier distance in the target frame, metres.
  int max_iterations = 2000;        // RANSAC iterations (minimal sets of 3).
  double confidence = 0.999;        // Stops early when this confidence of an all-inlier set is hit.
  double huber_scale_m = 2.0;       // Huber loss scale of the Ceres refinement, metres.
  bool refine = true;               // Run the Ceres refinement after RANSAC.
  // Weight of the vertical (z) residual relative to the horizontal ones, in (0, 1]. Consumer GPS
  // altitude is several times noisier than its horizontal position; with a known "up" of the
  // source (EstimateSim3Robust's src_up) a weight < 1 lets the horizontal fixes decide.
  double vertical_weight = 1.0;
  unsigned int seed = 42;  // RANSAC random seed (deterministic results).
  Status Check() const;
};

// Outcome of EstimateSim3Robust: the transform, per-pair residuals and inliers.
struct Sim3RobustResult {
  Sim3 dst_from_src;
  std::vector<double> residuals_m;  // |Apply(src_i) - dst_i| for every pair, metres.
  std::vector<bool> inliers;        // Within inlier_threshold_m after refinement.
  int num_inliers = 0;
  double rms_inliers_m = 0.0;     // RMS of inlier residuals, metres.
  double rms_all_m = 0.0;         // RMS of all residuals, metres.
  double rms_horizontal_m = 0.0;  // RMS of the x, y part of all residuals, metres.
  double rms_vertical_m = 0.0;    // RMS of the z part of all residuals, metres.
};

// RANSAC (Umeyama on minimal sets) + Ceres refinement with a Huber loss. FailedPrecondition when
// fewer than 3 pairs are given, all are collinear, or fewer than 3 inliers are found.
//
// With `src_up` (the source frame's up direction, e.g. from EstimateUpDirection()), RANSAC works
// on pairs in the horizontal plane of the target (x, y): rotation about the vertical, scale and
// horizontal translation from 2 correspondences, inliers by horizontal distance, the height offset
// from the median; the refinement then keeps the tilt given by `src_up` (4 degrees of freedom:
// yaw, scale, translation) and weights z residuals by options.vertical_weight. This is the
// estimator for consumer GPS, whose altitude can be off by tens of metres: left free, noisy
// altitudes over a nearly planar flight tilt a full 7-DoF fit by tens of degrees.
Expected<Sim3RobustResult> EstimateSim3Robust(const std::vector<Eigen::Vector3d>& src,
                                              const std::vector<Eigen::Vector3d>& dst,
                                              const Sim3RobustOptions& options,
                                              const Eigen::Vector3d* src_up = nullptr);

// The up direction of a nadir survey in its model frame: the normal of the plane fitted to the
// landmarks when they are clearly planar and the normal is within ~35 degrees of the mean
// viewing direction reversed, else minus the mean optical axis. Unit length; zero when the axes
// cancel out.
Eigen::Vector3d EstimateUpDirection(const std::vector<Eigen::Vector3d>& optical_axes,
                                    const std::vector<Eigen::Vector3d>& points);

// How GravityAlignAndScale() fixes the metric scale of a model without GPS.
struct MetricScaleHint {
  enum class Kind {
    kNone,          // Keep the SfM scale (arbitrary units).
    kFlyingHeight,  // Median camera height above the ground plane is `value_m`.
    kBaseline,      // Distance between the first and last camera centre is `value_m`.
  };
  Kind kind = Kind::kNone;
  double value_m = 0.0;  // Metres; must be positive unless kind is kNone.
};

// Similarity that makes a nadir model gravity-aligned (+z up, opposite to the mean optical axis,
// ground plane at z = 0 from a least-squares fit of `points`), centred on the mean camera centre
// in x, y, and metric when a hint is given. `camera_centres` and `optical_axes` (unit, in the model
// frame) are per registered image; `points` are landmarks (may be empty: then the plane is fitted
// to camera centres offset along the axis). FailedPrecondition with fewer than 2 cameras.
Expected<Sim3> GravityAlignAndScale(const std::vector<Eigen::Vector3d>& camera_centres,
                                    const std::vector<Eigen::Vector3d>& optical_axes,
                                    const std::vector<Eigen::Vector3d>& points,
                                    const MetricScaleHint& hint);

}  // namespace geo
}  // namespace helimap
