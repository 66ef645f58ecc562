#include "localizer/pnp.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <cmath>
#include <opencv2/calib3d.hpp>

namespace helimap {
namespace localizer {
namespace {

RigidTransform FromRvecTvec(const cv::Vec3d& rvec, const cv::Vec3d& tvec) {
  cv::Matx33d r;
  cv::Rodrigues(rvec, r);
  RigidTransform t;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) t.rotation(i, j) = r(i, j);
    t.translation(i) = tvec[i];
  }
  return t;
}

void ToRvecTvec(const RigidTransform& t, cv::Vec3d* rvec, cv::Vec3d* tvec) {
  cv::Matx33d r;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) r(i, j) = t.rotation(i, j);
    (*tvec)[i] = t.translation(i);
  }
  cv::Rodrigues(r, *rvec);
}

cv::Mat DistortionOf(const CameraIntrinsics& camera) {
  return (cv::Mat_<double>(1, 4) << camera.distortion[0], camera.distortion[1],
          camera.distortion[2], camera.distortion[3]);
}

// The RANSAC stage of EstimatePosePnp on centred points: true with a pose and its inliers, false
// with `message` set.
bool RansacPose(const std::vector<cv::Point3d>& obj, const std::vector<cv::Point2d>& img,
                const cv::Mat& k, const cv::Mat& dist, const PnpOptions& options, cv::Vec3d* rvec,
                cv::Vec3d* tvec, std::vector<int>* inliers, std::string* message) {
  try {
    if (options.solver == PnpSolver::kUsac) {
      cv::UsacParams p;
      p.confidence = options.ransac_confidence;
      p.maxIterations = options.ransac_iterations;
      p.threshold = options.ransac_reprojection_px;
      p.score = cv::SCORE_METHOD_MAGSAC;
      p.loMethod = cv::LOCAL_OPTIM_INNER_LO;
      p.sampler = cv::SAMPLING_UNIFORM;
      p.randomGeneratorState = 0;  // Deterministic, whatever thread runs it.
      cv::Mat k_copy = k.clone();  // The USAC overload may write an estimated matrix back.
      cv::Mat r, t;
      const bool ok = cv::solvePnPRansac(obj, img, k_copy, dist, r, t, *inliers, p);
      if (ok) {
        r.convertTo(r, CV_64F);
        t.convertTo(t, CV_64F);
        *rvec = cv::Vec3d(r.reshape(1, 3));
        *tvec = cv::Vec3d(t.reshape(1, 3));
      }
      return ok;
    }
    int flags = cv::SOLVEPNP_EPNP;
    switch (options.solver) {
      case PnpSolver::kSqpnp:
        flags = cv::SOLVEPNP_SQPNP;
        break;
      case PnpSolver::kIppe:
        flags = cv::SOLVEPNP_IPPE;
        break;
      case PnpSolver::kAp3p:
        flags = cv::SOLVEPNP_AP3P;
        break;
      default:
        break;
    }
    return cv::solvePnPRansac(obj, img, k, dist, *rvec, *tvec, false, options.ransac_iterations,
                              static_cast<float>(options.ransac_reprojection_px),
                              options.ransac_confidence, *inliers, flags);
  } catch (const cv::Exception& e) {
    *message =
        std::string("solvePnPRansac (") + PnpSolverName(options.solver) + ") failed: " + e.what();
    inliers->clear();
    return false;
  }
}

}  // namespace

const char* PnpSolverName(PnpSolver solver) {
  switch (solver) {
    case PnpSolver::kEpnp:
      return "epnp";
    case PnpSolver::kSqpnp:
      return "sqpnp";
    case PnpSolver::kIppe:
      return "ippe";
    case PnpSolver::kAp3p:
      return "ap3p";
    case PnpSolver::kUsac:
      return "usac";
  }
  return "?";
}

const char* PnpRefinementName(PnpRefinement refinement) {
  switch (refinement) {
    case PnpRefinement::kNone:
      return "none";
    case PnpRefinement::kLevenbergMarquardt:
      return "lm";
    case PnpRefinement::kVirtualVisualServoing:
      return "vvs";
  }
  return "?";
}

Expected<PnpSolver> PnpSolverFromName(const std::string& name) {
  for (PnpSolver s : {PnpSolver::kEpnp, PnpSolver::kSqpnp, PnpSolver::kIppe, PnpSolver::kAp3p,
                      PnpSolver::kUsac}) {
    if (name == PnpSolverName(s)) return s;
  }
  return Status::InvalidArgument("PnP solver '" + name +
                                 "': expected epnp, sqpnp, ippe, ap3p or usac");
}

Expected<PnpRefinement> PnpRefinementFromName(const std::string& name) {
  for (PnpRefinement r : {PnpRefinement::kNone, PnpRefinement::kLevenbergMarquardt,
                          PnpRefinement::kVirtualVisualServoing}) {
    if (name == PnpRefinementName(r)) return r;
  }
  return Status::InvalidArgument("PnP refinement '" + name + "': expected none, lm or vvs");
}

Status PnpOptions::Check() const {
  if (!(ransac_reprojection_px > 0.0)) {
    return Status::InvalidArgument("PnpOptions.ransac_reprojection_px must be > 0");
  }
  if (ransac_iterations < 1) return Status::InvalidArgument("PnpOptions.ransac_iterations >= 1");
  if (!(ransac_confidence > 0.0 && ransac_confidence < 1.0)) {
    return Status::InvalidArgument("PnpOptions.ransac_confidence must be in (0, 1)");
  }
  if (min_inliers < 6) return Status::InvalidArgument("PnpOptions.min_inliers must be >= 6");
  if (!(min_inlier_ratio >= 0.0 && min_inlier_ratio <= 1.0)) {
    return Status::InvalidArgument("PnpOptions.min_inlier_ratio must be in [0, 1]");
  }
  return Status::Ok();
}

Expected<PnpResult> EstimatePosePnp(const std::vector<Eigen::Vector3d>& points_world,
                                    const std::vector<cv::Point2f>& pixels,
                                    const CameraIntrinsics& camera, const PnpOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_RETURN_IF_ERROR(camera.Check());
  if (points_world.size() != pixels.size()) {
    return Status::InvalidArgument("EstimatePosePnp: " + std::to_string(points_world.size()) +
                                   " points but " + std::to_string(pixels.size()) + " pixels");
  }
  PnpResult result;
  result.num_matches = static_cast<int>(pixels.size());
  if (result.num_matches < options.min_inliers) {
    result.message = "only " + std::to_string(result.num_matches) + " 2D-3D matches";
    return result;
  }
  // Centre the points: PnP solvers are better conditioned near the origin (map coordinates can be
  // hundreds of metres).
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& p : points_world) centroid += p;
  centroid /= static_cast<double>(points_world.size());
  std::vector<cv::Point3d> obj;
  obj.reserve(points_world.size());
  for (const auto& p : points_world) {
    obj.emplace_back(p.x() - centroid.x(), p.y() - centroid.y(), p.z() - centroid.z());
  }
  std::vector<cv::Point2d> img(pixels.begin(), pixels.end());
  const cv::Mat k(camera.K());
  const cv::Mat dist = DistortionOf(camera);
  cv::Vec3d rvec, tvec;
  std::vector<int> inliers;
  const bool ok = RansacPose(obj, img, k, dist, options, &rvec, &tvec, &inliers, &result.message);
  if (!ok && !result.message.empty()) return result;
  if (!ok || static_cast<int>(inliers.size()) < options.min_inliers) {
    result.message = "PnP RANSAC found " + std::to_string(inliers.size()) + " inliers of " +
                     std::to_string(result.num_matches);
    return result;
  }
  std::vector<cv::Point3d> in_obj;
  std::vector<cv::Point2d> in_img;
  for (int i : inliers) {
    in_obj.push_back(obj[i]);
    in_img.push_back(img[i]);
  }
  if (options.refinement != PnpRefinement::kNone) {
    try {
      if (options.refinement == PnpRefinement::kLevenbergMarquardt) {
        cv::solvePnPRefineLM(in_obj, in_img, k, dist, rvec, tvec);
      } else {
        cv::solvePnPRefineVVS(in_obj, in_img, k, dist, rvec, tvec);
      }
    } catch (const cv::Exception& e) {
      result.message = std::string("PnP refinement failed: ") + e.what();
      return result;
    }
    // Re-collect inliers with the refined pose.
    std::vector<cv::Point2d> proj;
    cv::projectPoints(obj, rvec, tvec, k, dist, proj);
    inliers.clear();
    for (size_t i = 0; i < obj.size(); ++i) {
      if (std::hypot(proj[i].x - img[i].x, proj[i].y - img[i].y) <=
          options.ransac_reprojection_px) {
        inliers.push_back(static_cast<int>(i));
      }
    }
    in_obj.clear();
    in_img.clear();
    for (int i : inliers) {
      in_obj.push_back(obj[i]);
      in_img.push_back(img[i]);
    }
  }
  const int n = static_cast<int>(inliers.size());
  if (n < options.min_inliers ||
      n < options.min_inlier_ratio * static_cast<double>(result.num_matches)) {
    result.message = "PnP kept " + std::to_string(n) + " inliers of " +
                     std::to_string(result.num_matches) + " after refinement";
    return result;
  }
  // Residuals and Jacobian at the solution (columns 0..5 of projectPoints' Jacobian are d/drvec,
  // d/dtvec).
  std::vector<cv::Point2d> proj;
  cv::Mat jac;
  cv::projectPoints(in_obj, rvec, tvec, k, dist, proj, jac);
  Eigen::MatrixXd j(2 * n, 6);
  double ss = 0.0;
  for (int i = 0; i < n; ++i) {
    const double dx = proj[i].x - in_img[i].x, dy = proj[i].y - in_img[i].y;
    ss += dx * dx + dy * dy;
    for (int c = 0; c < 6; ++c) {
      j(2 * i, c) = jac.at<double>(2 * i, c);
      j(2 * i + 1, c) = jac.at<double>(2 * i + 1, c);
    }
  }
  const double dof = std::max(1, 2 * n - 6);
  const double sigma2 = std::max(ss / dof, 1e-4);  // Floor: a perfect fit is not a certain one.
  const Eigen::Matrix<double, 6, 6> jtj = j.transpose() * j;
  Eigen::FullPivLU<Eigen::Matrix<double, 6, 6>> lu(jtj);
  if (!lu.isInvertible()) {
    result.message = "PnP pose is degenerate (singular normal equations)";
    return result;
  }
  // Undo the centring: cam_from_world = cam_from_centred * centred_from_world, the translation
  // absorbs R * (-centroid); the rotation-vector part of the covariance is unchanged and the
  // translation covariance is propagated through t' = t - R c (first order, ignoring the rotation
  // coupling term d(Rc)/drvec, which is added below).
  RigidTransform cam_from_centred = FromRvecTvec(rvec, tvec);
  RigidTransform centred_from_world{Eigen::Matrix3d::Identity(), -centroid};
  result.cam_from_world = cam_from_centred * centred_from_world;
  const Eigen::Matrix<double, 6, 6> cov_centred = sigma2 * lu.inverse();
  // d t_world / d rvec by central differences of R(rvec) * (-centroid).
  Eigen::Matrix<double, 6, 6> a = Eigen::Matrix<double, 6, 6>::Identity();
  const double h = 1e-6;
  for (int c = 0; c < 3; ++c) {
    cv::Vec3d rp = rvec, rm = rvec;
    rp[c] += h;
    rm[c] -= h;
    const Eigen::Vector3d tp = FromRvecTvec(rp, tvec).rotation * (-centroid);
    const Eigen::Vector3d tm = FromRvecTvec(rm, tvec).rotation * (-centroid);
    a.block<3, 1>(3, c) = (tp - tm) / (2 * h);
  }
  result.covariance = a * cov_centred * a.transpose();
  result.camera_center_m =
      -result.cam_from_world.rotation.transpose() * result.cam_from_world.translation;
  // The centre in the centred frame is -R^T t; its covariance by central differences.
  Eigen::Matrix<double, 3, 6> dc;
  for (int c = 0; c < 6; ++c) {
    cv::Vec3d rp = rvec, rm = rvec, tp = tvec, tm = tvec;
    if (c < 3) {
      rp[c] += h;
      rm[c] -= h;
    } else {
      tp[c - 3] += h;
      tm[c - 3] -= h;
    }
    const RigidTransform p = FromRvecTvec(rp, tp), m = FromRvecTvec(rm, tm);
    dc.col(c) = (-p.rotation.transpose() * p.translation + m.rotation.transpose() * m.translation) /
                (2 * h);
  }
  result.camera_center_covariance = dc * cov_centred * dc.transpose();
  result.num_inliers = n;
  result.rms_reprojection_px = std::sqrt(ss / n);
  result.inliers = std::move(inliers);
  result.success = true;
  return result;
}

void RoverPoseWithCovariance(const RigidTransform& cam_from_world,
                             const Eigen::Matrix<double, 6, 6>& covariance,
                             const CameraMount& mount, Pose2* pose,
                             Eigen::Matrix3d* pose_covariance) {
  const Pose2 p0 = RoverPoseFromCamera(cam_from_world, mount);
  if (pose != nullptr) *pose = p0;
  if (pose_covariance == nullptr) return;
  cv::Vec3d rvec, tvec;
  ToRvecTvec(cam_from_world, &rvec, &tvec);
  Eigen::Matrix<double, 3, 6> d;
  const double h = 1e-6;
  for (int c = 0; c < 6; ++c) {
    cv::Vec3d rp = rvec, rm = rvec, tp = tvec, tm = tvec;
    if (c < 3) {
      rp[c] += h;
      rm[c] -= h;
    } else {
      tp[c - 3] += h;
      tm[c - 3] -= h;
    }
    const Pose2 a = RoverPoseFromCamera(FromRvecTvec(rp, tp), mount);
    const Pose2 b = RoverPoseFromCamera(FromRvecTvec(rm, tm), mount);
    d.col(c) =
        Eigen::Vector3d(a.x_m - b.x_m, a.y_m - b.y_m, WrapAngle(a.heading_rad - b.heading_rad)) /
        (2 * h);
  }
  *pose_covariance = d * covariance * d.transpose();
}

}  // namespace localizer
}  // namespace helimap
