#include "localizer/geometry.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace helimap {
namespace localizer {
namespace {

constexpr double kPi = 3.14159265358979323846;

// The rover camera's axes expressed in the body frame: x_cam = right = -Y, z_cam = forward tilted
// down by the pitch, y_cam = z_cam x x_cam (down in the image).
Eigen::Matrix3d BodyFromCamRotation(double pitch_down_rad) {
  const Eigen::Vector3d z(std::cos(pitch_down_rad), 0.0, -std::sin(pitch_down_rad));
  const Eigen::Vector3d x(0.0, -1.0, 0.0);
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d r;
  r.col(0) = x;
  r.col(1) = y;
  r.col(2) = z;
  return r;
}

// Body-frame ground distance (X) where the ray of pixel (u, v) meets the ground, or +inf when the
// ray does not descend.
double GroundDistanceOfPixel(const CameraIntrinsics& camera, const CameraMount& mount, double u,
                             double v) {
  const Eigen::Vector3d ray_cam((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0);
  const Eigen::Vector3d ray = BodyFromCamRotation(mount.pitch_down_rad) * ray_cam;
  if (ray.z() >= -1e-9) return std::numeric_limits<double>::infinity();
  const double s = mount.height_m / -ray.z();
  return mount.forward_m + s * ray.x();
}

}  // namespace

Expected<CameraIntrinsics> CameraIntrinsics::FromColmap(const std::string& model, int width,
                                                        int height,
                                                        const std::vector<double>& params) {
  CameraIntrinsics c;
  c.width = width;
  c.height = height;
  auto need = [&](size_t n) -> Status {
    if (params.size() != n) {
      return Status::InvalidArgument("camera model " + model + " needs " + std::to_string(n) +
                                     " parameters, got " + std::to_string(params.size()));
    }
    return Status::Ok();
  };
  if (model == "SIMPLE_PINHOLE" || model == "SIMPLE_RADIAL" || model == "RADIAL") {
    HELIMAP_RETURN_IF_ERROR(need(model == "SIMPLE_PINHOLE" ? 3 : model == "SIMPLE_RADIAL" ? 4 : 5));
    c.fx = c.fy = params[0];
    c.cx = params[1] - 0.5;
    c.cy = params[2] - 0.5;
    if (params.size() >= 4) c.distortion[0] = params[3];
    if (params.size() >= 5) c.distortion[1] = params[4];
  } else if (model == "PINHOLE" || model == "OPENCV") {
    HELIMAP_RETURN_IF_ERROR(need(model == "PINHOLE" ? 4 : 8));
    c.fx = params[0];
    c.fy = params[1];
    c.cx = params[2] - 0.5;
    c.cy = params[3] - 0.5;
    if (params.size() == 8) c.distortion = {params[4], params[5], params[6], params[7]};
  } else {
    return Status::Unsupported(
        "camera model " + model +
        " is not supported by the localizer (use a pinhole or OPENCV model)");
  }
  HELIMAP_RETURN_IF_ERROR(c.Check());
  return c;
}

Status CameraIntrinsics::Check() const {
  if (width <= 0 || height <= 0) {
    return Status::InvalidArgument("camera size must be positive, got " + std::to_string(width) +
                                   "x" + std::to_string(height));
  }
  if (!(fx > 0.0) || !(fy > 0.0)) return Status::InvalidArgument("camera focal length must be > 0");
  if (!std::isfinite(cx) || !std::isfinite(cy)) {
    return Status::InvalidArgument("camera principal point must be finite");
  }
  for (double d : distortion) {
    if (!std::isfinite(d)) return Status::InvalidArgument("camera distortion must be finite");
  }
  return Status::Ok();
}

bool CameraIntrinsics::HasDistortion() const {
  return std::any_of(distortion.begin(), distortion.end(), [](double d) { return d != 0.0; });
}

CameraIntrinsics CameraIntrinsics::Scaled(int new_width, int new_height) const {
  CameraIntrinsics c = *this;
  const double sx = static_cast<double>(new_width) / width;
  const double sy = static_cast<double>(new_height) / height;
  c.width = new_width;
  c.height = new_height;
  c.fx *= sx;
  c.fy *= sy;
  // Scaling acts on the COLMAP (corner-origin) coordinates; convert around it.
  c.cx = (cx + 0.5) * sx - 0.5;
  c.cy = (cy + 0.5) * sy - 0.5;
  return c;
}

Status CameraMount::Check() const {
  if (!(height_m > 0.0)) return Status::InvalidArgument("CameraMount.height_m must be > 0");
  if (!(pitch_down_rad > 0.0 && pitch_down_rad <= kPi / 2 + 1e-12)) {
    return Status::InvalidArgument("CameraMount.pitch_down_rad must be in (0, pi/2]");
  }
  if (!std::isfinite(forward_m)) return Status::InvalidArgument("CameraMount.forward_m not finite");
  return Status::Ok();
}

RigidTransform CamFromBody(const CameraMount& mount) {
  RigidTransform body_from_cam;
  body_from_cam.rotation = BodyFromCamRotation(mount.pitch_down_rad);
  body_from_cam.translation = Eigen::Vector3d(mount.forward_m, 0.0, mount.height_m);
  return body_from_cam.Inverse();
}

RigidTransform CamFromWorld(const Pose2& pose, double ground_z_m, const CameraMount& mount) {
  RigidTransform world_from_body;
  world_from_body.rotation =
      Eigen::AngleAxisd(pose.heading_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  world_from_body.translation = Eigen::Vector3d(pose.x_m, pose.y_m, ground_z_m);
  return CamFromBody(mount) * world_from_body.Inverse();
}

Pose2 RoverPoseFromCamera(const RigidTransform& cam_from_world, const CameraMount& mount) {
  // The body pose through the mount, world_from_body = world_from_cam * cam_from_body; heading =
  // azimuth of the body's x axis, position = the body origin. The body x axis is level in the body
  // frame, so a tilt between the map's z and the local vertical (a map registered to noisy GPS, a
  // rover on a slope) changes its azimuth only to second order; the optical axis, pitched down,
  // would turn by about tilt * tan(pitch) and the camera centre's ground point shift by
  // height * tilt (issue 14: 1.3 deg and 3.5 cm median on GPS-registered maps).
  const RigidTransform world_from_body = cam_from_world.Inverse() * CamFromBody(mount);
  const Eigen::Vector3d forward = world_from_body.rotation.col(0);
  Pose2 pose;
  pose.heading_rad = std::atan2(forward.y(), forward.x());
  pose.x_m = world_from_body.translation.x();
  pose.y_m = world_from_body.translation.y();
  return pose;
}

cv::Matx33d ImageFromGround(const CameraIntrinsics& camera, const CameraMount& mount) {
  const RigidTransform cam_from_body = CamFromBody(mount);
  // x_cam = R (X, Y, 0) + t = [r1 r2 t] (X, Y, 1).
  Eigen::Matrix3d m;
  m.col(0) = cam_from_body.rotation.col(0);
  m.col(1) = cam_from_body.rotation.col(1);
  m.col(2) = cam_from_body.translation;
  cv::Matx33d p;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) p(r, c) = m(r, c);
  }
  return camera.K() * p;
}

Eigen::Vector2d LookPointInBody(const CameraIntrinsics& camera, const CameraMount& mount,
                                double max_range_m) {
  const double near =
      std::max(0.0, GroundDistanceOfPixel(camera, mount, camera.cx, camera.height - 0.5));
  const double far = std::min(max_range_m, GroundDistanceOfPixel(camera, mount, camera.cx, -0.5));
  return {0.5 * (near + std::max(near, far)), 0.0};
}

Status BirdsEyeOptions::Check() const {
  if (!(near_m >= 0.0)) return Status::InvalidArgument("BirdsEyeOptions.near_m must be >= 0");
  if (!(far_m > near_m)) return Status::InvalidArgument("BirdsEyeOptions.far_m must be > near_m");
  if (!(half_width_m > 0.0)) {
    return Status::InvalidArgument("BirdsEyeOptions.half_width_m must be > 0");
  }
  if (!(gsd_m_per_px > 0.0)) {
    return Status::InvalidArgument("BirdsEyeOptions.gsd_m_per_px must be > 0");
  }
  if (max_side_px < 16) return Status::InvalidArgument("BirdsEyeOptions.max_side_px must be >= 16");
  return Status::Ok();
}

Eigen::Vector2d BirdsEyeView::GroundOfPixel(double u, double v) const {
  const cv::Vec3d g = ground_from_bev * cv::Vec3d(u, v, 1.0);
  return {g[0] / g[2], g[1] / g[2]};
}

cv::Point2d BirdsEyeView::PixelOfGround(double x_m, double y_m) const {
  const cv::Vec3d p = ground_from_bev.inv() * cv::Vec3d(x_m, y_m, 1.0);
  return {p[0] / p[2], p[1] / p[2]};
}

Expected<BirdsEyeView> ComputeBirdsEyeView(const CameraIntrinsics& camera, const CameraMount& mount,
                                           const BirdsEyeOptions& options) {
  HELIMAP_RETURN_IF_ERROR(camera.Check());
  HELIMAP_RETURN_IF_ERROR(mount.Check());
  HELIMAP_RETURN_IF_ERROR(options.Check());
  double near = options.near_m;
  if (near <= 0.0) {
    near = std::max(0.0, GroundDistanceOfPixel(camera, mount, camera.cx, camera.height - 0.5));
  }
  if (!(options.far_m > near)) {
    return Status::FailedPrecondition("bird's-eye view: far_m " + std::to_string(options.far_m) +
                                      " m is not beyond the nearest visible ground (" +
                                      std::to_string(near) + " m)");
  }
  const double gsd = options.gsd_m_per_px;
  BirdsEyeView view;
  view.gsd_m_per_px = gsd;
  const int w =
      std::min(options.max_side_px,
               std::max(1, static_cast<int>(std::lround(2.0 * options.half_width_m / gsd))));
  const int h = std::min(options.max_side_px,
                         std::max(1, static_cast<int>(std::lround((options.far_m - near) / gsd))));
  view.size = cv::Size(w, h);
  // Pixel centre (u, v) <-> ground (X, Y): X = far - (v + 0.5) gsd, Y = half_width - (u + 0.5) gsd.
  const double x0 = near + h * gsd - 0.5 * gsd;
  const double y0 = 0.5 * w * gsd - 0.5 * gsd;
  view.ground_from_bev = cv::Matx33d(0.0, -gsd, x0, -gsd, 0.0, y0, 0.0, 0.0, 1.0);
  const cv::Matx33d image_from_ground = ImageFromGround(camera, mount);
  view.image_from_bev = image_from_ground * view.ground_from_bev;
  // Every ground point of the grid must be in front of the camera (below the horizon).
  for (const auto& [u, v] : {std::pair<double, double>{0.0, 0.0}, {w - 1.0, 0.0}}) {
    const cv::Vec3d q = view.image_from_bev * cv::Vec3d(u, v, 1.0);
    if (q[2] <= 1e-6) {
      return Status::FailedPrecondition(
          "bird's-eye view: the far edge (" + std::to_string(options.far_m) +
          " m) is at or beyond the horizon for a camera pitched down by " +
          std::to_string(mount.pitch_down_rad * 180.0 / kPi) + " deg; reduce far_m");
    }
  }
  return view;
}

Expected<cv::Mat> WarpToBirdsEye(const cv::Mat& image, const CameraIntrinsics& camera,
                                 const BirdsEyeView& view) {
  if (image.empty()) return Status::InvalidArgument("WarpToBirdsEye: empty image");
  if (image.cols != camera.width || image.rows != camera.height) {
    return Status::InvalidArgument("WarpToBirdsEye: image is " + std::to_string(image.cols) + "x" +
                                   std::to_string(image.rows) + " but the camera is " +
                                   std::to_string(camera.width) + "x" +
                                   std::to_string(camera.height));
  }
  cv::Mat src = image;
  if (camera.HasDistortion()) {
    const cv::Mat dist = (cv::Mat_<double>(1, 4) << camera.distortion[0], camera.distortion[1],
                          camera.distortion[2], camera.distortion[3]);
    cv::undistort(image, src, cv::Mat(camera.K()), dist);
  }
  cv::Mat out;
  // WARP_INVERSE_MAP: the matrix maps output (bird's-eye) pixels to input pixels.
  cv::warpPerspective(src, out, cv::Mat(view.image_from_bev), view.size,
                      cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, cv::Scalar());
  return out;
}

}  // namespace localizer
}  // namespace helimap
