// Cameras of the simulator: COLMAP's OPENCV model (pinhole + k1,k2 radial + p1,p2 tangential) and
// `cam_from_world` poses, with the project's conventions (docs/coordinate_frames.md):
//   x_cam = R(q) * x_world + t, camera axes x right, y down, z forward;
//   pixel coordinates in the COLMAP convention: the centre of the top-left pixel is (0.5, 0.5).
// Every pixel coordinate in this library (Project, Unproject, cx/cy) uses that convention.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>

#include "base/status.h"

namespace helimap {
namespace sim {

// Intrinsics of one camera, COLMAP "OPENCV" model. Units: pixels (fx, fy, cx, cy), unitless k/p.
struct CameraModel {
  int width = 640;    // Image width in pixels.
  int height = 480;   // Image height in pixels.
  double fx = 500.0;  // Focal length along x, pixels.
  double fy = 500.0;  // Focal length along y, pixels.
  double cx = 320.0;  // Principal point x, pixels, COLMAP convention.
  double cy = 240.0;  // Principal point y, pixels, COLMAP convention.
  double k1 = 0.0;    // Radial distortion r^2 coefficient.
  double k2 = 0.0;    // Radial distortion r^4 coefficient.
  double p1 = 0.0;    // Tangential distortion coefficient.
  double p2 = 0.0;    // Tangential distortion coefficient.

  // Rejects non-positive sizes/focals and distortion so strong that the model folds over.
  Status Check() const;

  bool HasDistortion() const { return k1 != 0.0 || k2 != 0.0 || p1 != 0.0 || p2 != 0.0; }

  // Applies distortion to normalized image coordinates (x/z, y/z).
  Eigen::Vector2d Distort(const Eigen::Vector2d& normalized) const;
  // Inverts Distort() by fixed-point iteration (accurate to ~1e-10 for moderate distortion).
  Eigen::Vector2d Undistort(const Eigen::Vector2d& distorted) const;

  // Projects a point in the camera frame to pixels. Returns false when the point is not in front.
  bool ProjectCam(const Eigen::Vector3d& x_cam, Eigen::Vector2d* pixel) const;
  // The unit-length ray direction in the camera frame through `pixel`.
  Eigen::Vector3d UnprojectToRay(const Eigen::Vector2d& pixel) const;

  // A model scaled to another resolution (e.g. the video is half size): focals and centre scale.
  CameraModel Scaled(double factor) const;

  // cameras.json: {"model":"OPENCV","width":W,"height":H,"params":[fx,fy,cx,cy,k1,k2,p1,p2]}.
  std::string ToJson() const;
  static Expected<CameraModel> FromJson(const std::string& json_text, const std::string& origin);
};

// A rigid camera pose cam_from_world: x_cam = q * x_world + t. q is a unit Hamilton quaternion.
struct Pose {
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();

  // The camera centre in world coordinates, -R^T t.
  Eigen::Vector3d Centre() const { return -(q.conjugate() * t); }
  // The world-frame direction of camera axis k (0 = x right, 1 = y down, 2 = z forward).
  Eigen::Vector3d Axis(int k) const { return q.conjugate() * Eigen::Vector3d::Unit(k); }
  Eigen::Vector3d Transform(const Eigen::Vector3d& x_world) const { return q * x_world + t; }

  // Builds the pose of a camera at `centre_world` whose axes (x right, y down, z forward) are the
  // columns of `world_from_cam_rotation`.
  static Pose FromCentreAndRotation(const Eigen::Vector3d& centre_world,
                                    const Eigen::Matrix3d& world_from_cam_rotation);
};

// Projects a world point through pose and intrinsics. False if behind the camera.
bool ProjectWorld(const CameraModel& camera, const Pose& cam_from_world,
                  const Eigen::Vector3d& x_world, Eigen::Vector2d* pixel);

// Rotation whose columns are a camera's (x right, y down, z forward) axes in the world, for a
// camera looking along `forward_world` with image "up" as close as possible to `up_hint_world`.
Eigen::Matrix3d LookRotation(const Eigen::Vector3d& forward_world,
                             const Eigen::Vector3d& up_hint_world);

}  // namespace sim
}  // namespace helimap
