#include "tiler/camera_projection.h"

#include <cmath>
#include <string>

namespace helimap::tiler {

using featuredb::CameraModel;

Expected<PosedCamera> PosedCamera::Create(const featuredb::Camera& camera,
                                          const std::array<double, 4>& q,
                                          const std::array<double, 3>& t) {
  const std::string what = "camera " + std::to_string(camera.camera_id);
  const int n = featuredb::CameraModelNumParams(camera.model);
  if (n == 0 || static_cast<int>(camera.params.size()) != n) {
    return Status::InvalidArgument(what + ": model " + featuredb::CameraModelName(camera.model) +
                                   " with " + std::to_string(camera.params.size()) + " parameters");
  }
  if (camera.width == 0 || camera.height == 0) {
    return Status::InvalidArgument(what + ": zero image size");
  }
  PosedCamera c;
  const std::vector<double>& p = camera.params;
  switch (camera.model) {
    case CameraModel::kSimplePinhole:
      c.fx_ = c.fy_ = p[0], c.cx_ = p[1], c.cy_ = p[2];
      break;
    case CameraModel::kPinhole:
      c.fx_ = p[0], c.fy_ = p[1], c.cx_ = p[2], c.cy_ = p[3];
      break;
    case CameraModel::kSimpleRadial:
      c.fx_ = c.fy_ = p[0], c.cx_ = p[1], c.cy_ = p[2], c.k1_ = p[3];
      break;
    case CameraModel::kRadial:
      c.fx_ = c.fy_ = p[0], c.cx_ = p[1], c.cy_ = p[2], c.k1_ = p[3], c.k2_ = p[4];
      break;
    case CameraModel::kOpenCV:
      c.fx_ = p[0], c.fy_ = p[1], c.cx_ = p[2], c.cy_ = p[3];
      c.k1_ = p[4], c.k2_ = p[5], c.p1_ = p[6], c.p2_ = p[7];
      break;
    case CameraModel::kFullOpenCV:
      c.fx_ = p[0], c.fy_ = p[1], c.cx_ = p[2], c.cy_ = p[3];
      c.k1_ = p[4], c.k2_ = p[5], c.p1_ = p[6], c.p2_ = p[7];
      c.k3_ = p[8], c.k4_ = p[9], c.k5_ = p[10], c.k6_ = p[11];
      break;
    default:
      return Status::Unsupported(what + ": camera model " +
                                 featuredb::CameraModelName(camera.model) +
                                 " is not supported by the tiler");
  }
  if (!(c.fx_ > 0) || !(c.fy_ > 0)) return Status::InvalidArgument(what + ": focal length <= 0");
  c.distorted_ = c.k1_ != 0 || c.k2_ != 0 || c.k3_ != 0 || c.k4_ != 0 || c.k5_ != 0 || c.k6_ != 0 ||
                 c.p1_ != 0 || c.p2_ != 0;
  c.q_ = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized();
  c.t_ = Eigen::Vector3d(t[0], t[1], t[2]);
  c.centre_ = -(c.q_.conjugate() * c.t_);
  c.width_ = static_cast<int>(camera.width);
  c.height_ = static_cast<int>(camera.height);
  return c;
}

Eigen::Vector2d PosedCamera::Distort(const Eigen::Vector2d& n) const {
  if (!distorted_) return n;
  const double x = n.x(), y = n.y();
  const double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
  const double radial = (1 + k1_ * r2 + k2_ * r4 + k3_ * r6) / (1 + k4_ * r2 + k5_ * r4 + k6_ * r6);
  return {x * radial + 2 * p1_ * x * y + p2_ * (r2 + 2 * x * x),
          y * radial + p1_ * (r2 + 2 * y * y) + 2 * p2_ * x * y};
}

Eigen::Vector2d PosedCamera::Undistort(const Eigen::Vector2d& d) const {
  if (!distorted_) return d;
  // Newton iterations on Distort(n) = d with a numeric Jacobian, as COLMAP's IterativeUndistortion.
  Eigen::Vector2d n = d;
  for (int it = 0; it < 50; ++it) {
    const Eigen::Vector2d f = Distort(n) - d;
    if (f.squaredNorm() < 1e-24) break;
    const double h = 1e-7 * std::max(1.0, n.norm());
    Eigen::Matrix2d jac;
    jac.col(0) =
        (Distort(n + Eigen::Vector2d(h, 0)) - Distort(n - Eigen::Vector2d(h, 0))) / (2 * h);
    jac.col(1) =
        (Distort(n + Eigen::Vector2d(0, h)) - Distort(n - Eigen::Vector2d(0, h))) / (2 * h);
    const double det = jac.determinant();
    if (std::abs(det) < 1e-12) break;
    n -= jac.inverse() * f;
  }
  return n;
}

bool PosedCamera::Project(const Eigen::Vector3d& x_map, Eigen::Vector2d* pixel) const {
  const Eigen::Vector3d x = q_ * x_map + t_;
  if (x.z() <= 1e-9) return false;
  const Eigen::Vector2d n(x.x() / x.z(), x.y() / x.z());
  // Beyond about 1.5 (56 degrees off axis for a nadir survey camera) polynomial models may fold
  // back; such points are treated as outside the image.
  if (distorted_ && n.squaredNorm() > 2.25) return false;
  const Eigen::Vector2d d = Distort(n);
  *pixel = Eigen::Vector2d(fx_ * d.x() + cx_, fy_ * d.y() + cy_);
  return true;
}

Eigen::Vector3d PosedCamera::RayDirection(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector2d d((pixel.x() - cx_) / fx_, (pixel.y() - cy_) / fy_);
  const Eigen::Vector2d n = Undistort(d);
  return (q_.conjugate() * Eigen::Vector3d(n.x(), n.y(), 1.0)).normalized();
}

}  // namespace helimap::tiler
