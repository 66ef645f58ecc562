// Rover camera geometry: intrinsics, the camera's mounting on the body, the rover pose <-> camera
// pose relation, and inverse perspective mapping (IPM) to a bird's-eye view.
//
// Frames (docs/coordinate_frames.md): the map/world frame is right-handed with z up; the rover body
// has x forward, y left, z up, its origin on the ground below the camera mast; the camera has
// COLMAP/OpenCV axes (x right, y down, z forward). The camera sits `height_m` above the body origin
// (plus `forward_m` ahead of it), looking forward and pitched down by `pitch_down_rad`.
//
// Why a bird's-eye view: aerial images look straight down, the rover looks obliquely forward; the
// perspective foreshortening of the ground is what breaks descriptor matching between them. If the
// ground in front of the rover is locally planar, the homography
//
//   H_image_from_ground = K R_cam_from_body [e1 e2 -C_body]        (C_body: camera centre)
//
// maps a ground point (X forward, Y left, metres) to a rover pixel, and resampling the rover image
// on a metric ground grid removes the foreshortening: the result looks like a small nadir image
// with a known ground sample distance, which SURF matches against the map far better.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "localizer/particle_filter.h"

namespace helimap {
namespace localizer {

// A pinhole camera with optional OpenCV (k1, k2, p1, p2) distortion, in the in-memory OpenCV pixel
// convention (centre of the top-left pixel at (0, 0)). FromColmap() converts from the file
// convention (0.5 subtracted from cx, cy).
struct CameraIntrinsics {
  int width = 0;                                    // Pixels.
  int height = 0;                                   // Pixels.
  double fx = 0.0;                                  // Focal length, pixels.
  double fy = 0.0;                                  // Focal length, pixels.
  double cx = 0.0;                                  // Principal point, pixels, OpenCV convention.
  double cy = 0.0;                                  // Principal point, pixels, OpenCV convention.
  std::array<double, 4> distortion = {0, 0, 0, 0};  // k1, k2, p1, p2 (OpenCV order).

  // Builds intrinsics from a COLMAP model name and parameters (COLMAP pixel convention):
  // SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV. InvalidArgument otherwise.
  static Expected<CameraIntrinsics> FromColmap(const std::string& model, int width, int height,
                                               const std::vector<double>& params);
  // Rejects non-positive sizes or focal lengths.
  Status Check() const;
  cv::Matx33d K() const { return {fx, 0, cx, 0, fy, cy, 0, 0, 1}; }
  bool HasDistortion() const;
  // This camera for an image resized to (new_width, new_height).
  CameraIntrinsics Scaled(int new_width, int new_height) const;
};

// How the rover camera is mounted on the body (mount.json: {"height_m", "pitch_down_deg"}; JSON
// readers are in localizer/io.h, outside the rover library).
struct CameraMount {
  double height_m = 1.0;        // Camera centre above the ground (body origin), metres (> 0).
  double pitch_down_rad = 0.4;  // Optical axis below the horizontal, radians, in (0, pi/2].
  double forward_m = 0.0;       // Camera centre ahead of the body origin, metres.

  Status Check() const;
};

// A rigid transform x_b = R x_a + t ("b_from_a").
struct RigidTransform {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Vector3d operator*(const Eigen::Vector3d& x) const { return rotation * x + translation; }
  RigidTransform Inverse() const {
    return {rotation.transpose(), -rotation.transpose() * translation};
  }
  RigidTransform operator*(const RigidTransform& o) const {
    return {rotation * o.rotation, rotation * o.translation + translation};
  }
};

// cam_from_body of a mounted camera.
RigidTransform CamFromBody(const CameraMount& mount);

// cam_from_world of the rover camera when the body is at `pose` with its origin at height
// `ground_z_m` (the body's z axis is the world's: the ground is taken as level under the rover).
RigidTransform CamFromWorld(const Pose2& pose, double ground_z_m, const CameraMount& mount);

// The rover pose (x, y, heading) whose camera has pose `cam_from_world`: the body pose
// world_from_body = cam_from_world^-1 * CamFromBody(mount); (x, y) is its origin and heading the
// azimuth of its x axis (forward). For a level body this is the camera's optical axis projected on
// the ground plane; when the map's z is not the local vertical (a map registered to noisy GPS, a
// tilted rover) the body axis is right to second order in the tilt, the optical axis only to first.
Pose2 RoverPoseFromCamera(const RigidTransform& cam_from_world, const CameraMount& mount);

// Homography from body-frame ground points (X forward, Y left, metres, homogeneous) to pixels of
// the undistorted rover image.
cv::Matx33d ImageFromGround(const CameraIntrinsics& camera, const CameraMount& mount);

// The ground point (body frame, metres) the camera looks at: the middle of the visible ground
// between the near edge of the image and `max_range_m` along the optical axis's azimuth. This is
// where the image's content is, so it is where the observation model compares a particle with the
// map (not the rover's own position).
Eigen::Vector2d LookPointInBody(const CameraIntrinsics& camera, const CameraMount& mount,
                                double max_range_m);

// The bird's-eye resampling grid.
struct BirdsEyeOptions {
  double near_m = 0.0;         // Nearest ground distance shown, metres ahead of the body
                               // origin; 0 = the image's bottom edge.
  double far_m = 12.0;         // Farthest ground distance shown, metres (> near_m).
  double half_width_m = 6.0;   // Lateral half-width shown, metres (> 0).
  double gsd_m_per_px = 0.02;  // Ground sample distance of the output, metres per pixel.
  int max_side_px = 2048;      // Largest output side, pixels (the grid is clipped to it).
  Status Check() const;
};

// An inverse perspective mapping: where each bird's-eye pixel comes from in the rover image.
// Bird's-eye image: column u grows to the rover's right (-Y), row v grows towards the rover (-X),
// so "up" in the image is forward, like a map seen with the rover heading up.
struct BirdsEyeView {
  cv::Size size;                // Output size, pixels.
  double gsd_m_per_px = 0.0;    // Metres per output pixel.
  cv::Matx33d ground_from_bev;  // Bird's-eye pixel (OpenCV convention) -> ground (X, Y, 1).
  cv::Matx33d image_from_bev;   // Bird's-eye pixel -> undistorted rover pixel.
  // The body-frame ground point of a bird's-eye pixel.
  Eigen::Vector2d GroundOfPixel(double u, double v) const;
  // The bird's-eye pixel of a body-frame ground point.
  cv::Point2d PixelOfGround(double x_m, double y_m) const;
};

// Computes the bird's-eye grid for a camera, mount and options. FailedPrecondition when the
// requested far distance lies beyond the horizon or no ground is visible.
Expected<BirdsEyeView> ComputeBirdsEyeView(const CameraIntrinsics& camera, const CameraMount& mount,
                                           const BirdsEyeOptions& options);

// Warps (undistorting first when the camera has distortion) a rover image to the bird's-eye view;
// pixels that see no ground are 0. InvalidArgument for an empty image or one whose size is not the
// camera's.
Expected<cv::Mat> WarpToBirdsEye(const cv::Mat& image, const CameraIntrinsics& camera,
                                 const BirdsEyeView& view);

}  // namespace localizer
}  // namespace helimap
