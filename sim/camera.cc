#include "sim/camera.h"

#include <cmath>
#include <nlohmann/json.hpp>
#include <sstream>

namespace helimap {
namespace sim {

Status CameraModel::Check() const {
  if (width <= 0 || height <= 0) {
    return Status::InvalidArgument("camera: width and height must be positive");
  }
  if (!(fx > 0.0) || !(fy > 0.0)) return Status::InvalidArgument("camera: fx and fy must be > 0");
  if (!std::isfinite(cx) || !std::isfinite(cy)) {
    return Status::InvalidArgument("camera: cx, cy must be finite");
  }
  // The radial factor must stay monotonic over the image: d/dr (r + k1 r^3 + k2 r^5) > 0 at the
  // corner radius, otherwise two rays land on one pixel.
  const double xr = std::max(cx, width - cx) / fx, yr = std::max(cy, height - cy) / fy;
  const double r2 = xr * xr + yr * yr;
  if (1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2 <= 0.1) {
    return Status::InvalidArgument("camera: k1/k2 distortion folds over inside the image");
  }
  if (std::abs(p1) > 0.1 || std::abs(p2) > 0.1) {
    return Status::InvalidArgument("camera: |p1|, |p2| must be <= 0.1");
  }
  return Status::Ok();
}

Eigen::Vector2d CameraModel::Distort(const Eigen::Vector2d& n) const {
  const double x = n.x(), y = n.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + k1 * r2 + k2 * r2 * r2;
  return {x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
          y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y};
}

Eigen::Vector2d CameraModel::Undistort(const Eigen::Vector2d& d) const {
  if (!HasDistortion()) return d;
  // Newton iterations on Distort(n) = d with a numeric Jacobian; converges in a few steps.
  Eigen::Vector2d n = d;
  for (int it = 0; it < 20; ++it) {
    const Eigen::Vector2d f = Distort(n) - d;
    if (f.squaredNorm() < 1e-24) break;
    const double h = 1e-7;
    Eigen::Matrix2d j;
    j.col(0) = (Distort(n + Eigen::Vector2d(h, 0)) - Distort(n)) / h;
    j.col(1) = (Distort(n + Eigen::Vector2d(0, h)) - Distort(n)) / h;
    n -= j.inverse() * f;
  }
  return n;
}

bool CameraModel::ProjectCam(const Eigen::Vector3d& x_cam, Eigen::Vector2d* pixel) const {
  if (x_cam.z() <= 1e-12) return false;
  const Eigen::Vector2d d = Distort({x_cam.x() / x_cam.z(), x_cam.y() / x_cam.z()});
  *pixel = {fx * d.x() + cx, fy * d.y() + cy};
  return true;
}

Eigen::Vector3d CameraModel::UnprojectToRay(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector2d n = Undistort({(pixel.x() - cx) / fx, (pixel.y() - cy) / fy});
  return Eigen::Vector3d(n.x(), n.y(), 1.0).normalized();
}

CameraModel CameraModel::Scaled(double factor) const {
  CameraModel c = *this;
  c.width = std::max(1, static_cast<int>(std::lround(width * factor)));
  c.height = std::max(1, static_cast<int>(std::lround(height * factor)));
  const double sx = static_cast<double>(c.width) / width,
               sy = static_cast<double>(c.height) / height;
  c.fx *= sx;
  c.fy *= sy;
  c.cx *= sx;
  c.cy *= sy;
  return c;
}

std::string CameraModel::ToJson() const {
  nlohmann::json j;
  j["model"] = "OPENCV";
  j["width"] = width;
  j["height"] = height;
  j["params"] = {fx, fy, cx, cy, k1, k2, p1, p2};
  return j.dump(2) + "\n";
}

Expected<CameraModel> CameraModel::FromJson(const std::string& json_text,
                                            const std::string& origin) {
  nlohmann::json j = nlohmann::json::parse(json_text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) {
    return Status::Corruption(origin + ": not a JSON object");
  }
  if (!j.contains("model") || j["model"] != "OPENCV") {
    return Status::Unsupported(origin + ": only camera model \"OPENCV\" is supported");
  }
  if (!j.contains("width") || !j["width"].is_number_integer() || !j.contains("height") ||
      !j["height"].is_number_integer()) {
    return Status::Corruption(origin + ": missing integer width/height");
  }
  if (!j.contains("params") || !j["params"].is_array() || j["params"].size() != 8) {
    return Status::Corruption(origin + ": \"params\" must be 8 numbers [fx,fy,cx,cy,k1,k2,p1,p2]");
  }
  double p[8];
  for (int i = 0; i < 8; ++i) {
    if (!j["params"][i].is_number()) return Status::Corruption(origin + ": params must be numbers");
    p[i] = j["params"][i].get<double>();
  }
  CameraModel c;
  c.width = j["width"].get<int>();
  c.height = j["height"].get<int>();
  c.fx = p[0];
  c.fy = p[1];
  c.cx = p[2];
  c.cy = p[3];
  c.k1 = p[4];
  c.k2 = p[5];
  c.p1 = p[6];
  c.p2 = p[7];
  Status s = c.Check();
  if (!s.ok()) return s.WithContext(origin);
  return c;
}

Pose Pose::FromCentreAndRotation(const Eigen::Vector3d& centre_world,
                                 const Eigen::Matrix3d& world_from_cam_rotation) {
  Pose p;
  const Eigen::Matrix3d r = world_from_cam_rotation.transpose();
  p.q = Eigen::Quaterniond(r).normalized();
  if (p.q.w() < 0) p.q.coeffs() *= -1.0;  // Canonical sign: qw >= 0.
  p.t = -(p.q * centre_world);
  return p;
}

bool ProjectWorld(const CameraModel& camera, const Pose& cam_from_world,
                  const Eigen::Vector3d& x_world, Eigen::Vector2d* pixel) {
  return camera.ProjectCam(cam_from_world.Transform(x_world), pixel);
}

Eigen::Matrix3d LookRotation(const Eigen::Vector3d& forward_world,
                             const Eigen::Vector3d& up_hint_world) {
  const Eigen::Vector3d z = forward_world.normalized();
  // Image y points down, i.e. away from the up hint.
  Eigen::Vector3d y = -(up_hint_world - up_hint_world.dot(z) * z);
  if (y.norm() < 1e-9) y = z.unitOrthogonal();
  y.normalize();
  const Eigen::Vector3d x = y.cross(z);
  Eigen::Matrix3d r;
  r.col(0) = x;
  r.col(1) = y;
  r.col(2) = z;
  return r;
}

}  // namespace sim
}  // namespace helimap
