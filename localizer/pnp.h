// A metric 6-DoF pose of the rover camera from 2D-3D matches: PnP inside RANSAC, refined with
// Levenberg-Marquardt on the inliers, with a first-order covariance.
//
// The inliers' reprojection residuals r(theta) with theta = (rotation vector, translation) of
// cam_from_world give J = dr/dtheta (OpenCV's projectPoints Jacobian); the covariance is
// sigma^2 (J^T J)^-1 with sigma^2 = |r|^2 / (2n - 6), the usual least-squares estimate. The rover
// pose (x, y, heading) and its covariance follow by numerically propagating through
// RoverPoseFromCamera().
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "localizer/geometry.h"
#include "localizer/particle_filter.h"

namespace helimap {
namespace localizer {

// How the pose is found among the 2D-3D matches (issue 14 item 3; docs/localizer.md "PnP on
// near-planar ground" has the measurements behind the default).
enum class PnpSolver {
  kEpnp,   // OpenCV's classic RANSAC, EPnP on 5-point samples and on the inliers.
  kSqpnp,  // Classic RANSAC with EPnP samples; SQPnP (globally optimal) on the inliers.
  kIppe,   // Classic RANSAC with EPnP samples; IPPE (planar objects) on the inliers.
  kAp3p,   // Classic RANSAC with AP3P on 4-point samples; EPnP on the inliers.
  kUsac,   // OpenCV's USAC (cv::UsacParams): P3P samples, MAGSAC++ scoring, local optimization.
};

// How the RANSAC pose is polished on its inliers before the covariance is computed.
enum class PnpRefinement {
  kNone,
  kLevenbergMarquardt,     // cv::solvePnPRefineLM.
  kVirtualVisualServoing,  // cv::solvePnPRefineVVS.
};

// Parses "epnp", "sqpnp", "ippe", "ap3p", "usac" / "none", "lm", "vvs" (for CLIs and benchmarks).
Expected<PnpSolver> PnpSolverFromName(const std::string& name);
Expected<PnpRefinement> PnpRefinementFromName(const std::string& name);
const char* PnpSolverName(PnpSolver solver);
const char* PnpRefinementName(PnpRefinement refinement);

struct PnpOptions {
  PnpSolver solver = PnpSolver::kEpnp;  // Minimal solver / RANSAC flavour.
  double ransac_reprojection_px = 4.0;  // RANSAC inlier threshold, pixels.
  int ransac_iterations = 1000;         // RANSAC iterations (an upper bound for USAC).
  double ransac_confidence = 0.999;     // RANSAC confidence, in (0, 1).
  int min_inliers = 15;                 // Fewer inliers: no pose.
  double min_inlier_ratio = 0.2;        // Fewer inliers than this fraction of matches: no pose.
  PnpRefinement refinement = PnpRefinement::kLevenbergMarquardt;  // Polish on the inliers.
  Status Check() const;
};

struct PnpResult {
  bool success = false;           // A pose passed the inlier thresholds.
  std::string message;            // Why not, when !success.
  RigidTransform cam_from_world;  // The camera pose.
  // Covariance of (rotation vector [rad], translation [m]) of cam_from_world, 6x6.
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Vector3d camera_center_m = Eigen::Vector3d::Zero();           // -R^T t, world frame.
  Eigen::Matrix3d camera_center_covariance = Eigen::Matrix3d::Zero();  // m^2.
  int num_matches = 0;                                                 // 2D-3D matches offered.
  int num_inliers = 0;               // RANSAC inliers (after refinement).
  double rms_reprojection_px = 0.0;  // Over the inliers.
  std::vector<int> inliers;          // Indices into the input.
};

// Estimates cam_from_world from `points_world` (metres) and `pixels` (undistorted or with the
// camera's distortion; OpenCV pixel convention). InvalidArgument for mismatched sizes or bad
// options; a result with success == false (and a message) when the data do not give a pose.
Expected<PnpResult> EstimatePosePnp(const std::vector<Eigen::Vector3d>& points_world,
                                    const std::vector<cv::Point2f>& pixels,
                                    const CameraIntrinsics& camera, const PnpOptions& options);

// The rover pose implied by a camera pose with covariance (6x6 as in PnpResult), and its 3x3
// covariance of (x, y, heading), by central differences through RoverPoseFromCamera().
void RoverPoseWithCovariance(const RigidTransform& cam_from_world,
                             const Eigen::Matrix<double, 6, 6>& covariance,
                             const CameraMount& mount, Pose2* pose,
                             Eigen::Matrix3d* pose_covariance);

}  // namespace localizer
}  // namespace helimap
