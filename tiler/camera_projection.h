// Projection through the COLMAP camera models stored in a map package (featuredb::Camera), used to
// find image footprints on the ground and to sample aerial images for the orthomosaic.
//
// Conventions (docs/coordinate_frames.md): x_cam = R(q) * x_map + t with q = (qw, qx, qy, qz);
// camera axes x right, y down, z forward; pixels in COLMAP's convention (the centre of the top-left
// pixel is (0.5, 0.5)). The distortion formulas are COLMAP's (colmap/base/camera_models.h).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "base/status.h"
#include "featuredb/map_data.h"

namespace helimap::tiler {

// A camera model with its pose, ready to project map points. Cheap to copy; thread-compatible.
class PosedCamera {
 public:
  // Checks the model (pinhole, radial and OpenCV families; fisheye is Unsupported) and the number
  // of parameters. The message names the camera id.
  static Expected<PosedCamera> Create(const featuredb::Camera& camera,
                                      const std::array<double, 4>& cam_from_map_q,
                                      const std::array<double, 3>& cam_from_map_t);

  // Projects a map point to pixels (COLMAP convention). False when the point is behind the camera
  // (z_cam <= 1e-9) or distortion folds over (normalized radius beyond the monotonic range).
  bool Project(const Eigen::Vector3d& x_map, Eigen::Vector2d* pixel) const;
  // The unit ray direction in the map frame through `pixel` (iterative undistortion).
  Eigen::Vector3d RayDirection(const Eigen::Vector2d& pixel) const;
  // Camera centre in the map frame, -R^T t.
  const Eigen::Vector3d& centre() const { return centre_; }
  // Mean focal length, pixels.
  double focal_px() const { return 0.5 * (fx_ + fy_); }
  int width() const { return width_; }
  int height() const { return height_; }

 private:
  Eigen::Vector2d Distort(const Eigen::Vector2d& n) const;
  Eigen::Vector2d Undistort(const Eigen::Vector2d& d) const;

  Eigen::Quaterniond q_ = Eigen::Quaterniond::Identity();
  Eigen::Vector3d t_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d centre_ = Eigen::Vector3d::Zero();
  double fx_ = 1, fy_ = 1, cx_ = 0, cy_ = 0;
  // Radial k1..k6 (rational: k4..k6 in the denominator as in FULL_OPENCV) and tangential p1, p2.
  double k1_ = 0, k2_ = 0, k3_ = 0, k4_ = 0, k5_ = 0, k6_ = 0, p1_ = 0, p2_ = 0;
  bool distorted_ = false;
  int width_ = 0, height_ = 0;
};

}  // namespace helimap::tiler
