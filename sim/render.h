// Rendering the terrain: perspective images by ray casting (any OPENCV-model camera, any pose) and
// true orthophotos, with Lambertian shading under a sun direction, cast shadows from a precomputed
// shadow map, prefiltered procedural texture (octaves finer than a pixel's ground footprint are
// dropped, so there is no texture aliasing), optional supersampling and a little deterministic
// sensor noise.
//
// Image formation (linear light, then a 1/2.2 gamma to 8 bits):
//   L = exposure * albedo(x) * (ambient + (1 - ambient) * shadow(x) * max(0, n(x) . s))
// with s the unit vector towards the sun and n the shading normal (heightfield normal perturbed by
// the millimetre-scale bump texture).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "base/status.h"
#include "sim/camera.h"
#include "sim/terrain.h"

namespace helimap {
namespace sim {

// Where the sun is. Azimuth is measured from north (+y) towards east (+x), like a compass.
struct SunAngles {
  double azimuth_deg = 135.0;   // Compass azimuth of the sun, degrees.
  double elevation_deg = 35.0;  // Elevation above the horizon, degrees (0, 90].
  Status Check() const;
  // Unit vector from the ground towards the sun, world frame (x east, y north, z up).
  Eigen::Vector3d Direction() const;
};

// Sun visibility at every heightfield vertex for one sun direction (1 lit, 0 in shadow), found by
// casting a ray from each vertex towards the sun. Immutable after Compute(); thread-safe to read.
class ShadowMap {
 public:
  // Computes the map using all cores. Deterministic.
  static ShadowMap Compute(const Terrain& terrain, const SunAngles& sun);
  // Bilinear visibility in [0, 1]; 1 outside the terrain.
  double At(double x_m, double y_m) const;
  const SunAngles& sun() const { return sun_; }

 private:
  int nx_ = 0, ny_ = 0;
  double cell_ = 0.01;
  SunAngles sun_;
  std::vector<uint8_t> lit_;  // 0..255 per vertex.
};

struct RenderOptions {
  int samples_per_axis = 1;        // Supersampling: S x S rays per pixel (box filter).
  double ambient = 0.28;           // Sky light fraction, [0, 1).
  double exposure = 1.25;          // Linear gain before the gamma curve.
  double noise_sigma_dn = 1.2;     // Sensor noise, standard deviation in 8-bit levels (0 = none).
  bool bump = true;                // Millimetre bump texture in the shading normal.
  bool want_world_points = false;  // Also return each pixel's hit point (centre ray), for tests.
  // Power applied to the gamma-encoded value in [0, 1] before the noise, [0.5, 2]: the tone curve
  // becomes x^(gamma_power / 2.2) (exposure jitter); 1 = the plain 1/2.2 curve.
  double gamma_power = 1.0;
  Status Check() const;
};

// One frame's auto-exposure change (a camera that meters every frame anew): `gain` multiplies
// RenderOptions::exposure (linear light) and `gamma_power` multiplies RenderOptions::gamma_power.
struct ExposureChange {
  double gain = 1.0;
  double gamma_power = 1.0;
  // `base` with this change applied.
  RenderOptions Apply(const RenderOptions& base) const;
};

// Draws a frame's exposure change for an exposure jitter `jitter` in [0, 0.9]: gain uniform in
// [1 - jitter, 1 + jitter], gamma power uniform in [1 - jitter / 10, 1 + jitter / 10]. A pure
// function of (jitter, seed): use one seed per frame. jitter 0 gives no change.
ExposureChange DrawExposureChange(double jitter, uint64_t seed);

// A rendered image: 8-bit BGR (OpenCV order) and, if requested, CV_32FC3 world hit points of the
// pixel-centre rays (NaN where the ray hit nothing).
struct RenderResult {
  cv::Mat image;
  cv::Mat world_points;
};

// Renders `camera` at `cam_from_world` over `terrain`, lit as described by `shadow` (whose sun is
// used). `noise_seed` selects the sensor noise pattern (use a different value per frame).
// Parallel over rows (cv::parallel_for_); the result does not depend on the thread count.
RenderResult RenderPerspective(const Terrain& terrain, const ShadowMap& shadow,
                               const CameraModel& camera, const Pose& cam_from_world,
                               const RenderOptions& options, uint64_t noise_seed);

// Renders a frame whose camera moves while the shutter is open (motion blur): each pixel's linear
// radiance is averaged over `exposure_poses` (sub-frame poses spread evenly over the exposure, see
// TimedPose::exposure), then gamma-encoded and noised once, as a sensor integrates light during
// the exposure. World points (if requested) are those of the middle pose. With one pose the result
// is RenderPerspective's; `exposure_poses` must not be empty.
RenderResult RenderMotionBlurred(const Terrain& terrain, const ShadowMap& shadow,
                                 const CameraModel& camera, const std::vector<Pose>& exposure_poses,
                                 const RenderOptions& options, uint64_t noise_seed);

// A north-up orthophoto of the world rectangle [x0, x0 + cols*gsd] x [y_top - rows*gsd, y_top]:
// pixel (c, r) (0-based) shows world point (x0 + (c + 0.5) gsd, y_top - (r + 0.5) gsd).
cv::Mat RenderOrthophoto(const Terrain& terrain, const ShadowMap& shadow, double x0_m,
                         double y_top_m, double gsd_m, int cols, int rows,
                         const RenderOptions& options, uint64_t noise_seed);

}  // namespace sim
}  // namespace helimap
