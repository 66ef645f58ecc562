#include "sim/render.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>

#include "sim/noise.h"

namespace helimap {
namespace sim {
namespace {

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;

// Butterscotch Martian sky, linear RGB, for rays that leave the scene.
const Eigen::Vector3d kSky(0.55, 0.38, 0.25);

// Linear radiance -> 8-bit with a 1/2.2 gamma, through a lookup table.
class GammaTable {
 public:
  GammaTable() {
    for (int i = 0; i < kSize; ++i)
      table_[i] = std::pow(static_cast<double>(i) / (kSize - 1), 1.0 / 2.2) * 255.0;
  }
  double operator()(double linear) const {
    const double x = std::clamp(linear, 0.0, 1.0) * (kSize - 1);
    const int i = std::min(static_cast<int>(x), kSize - 2);
    const double f = x - i;
    return table_[i] * (1.0 - f) + table_[i + 1] * f;
  }

 private:
  static constexpr int kSize = 4097;
  double table_[kSize];
};

const GammaTable& Gamma() {
  static const GammaTable* table = new GammaTable();
  return *table;
}

// Approximately normal noise with unit variance from one hash (Irwin-Hall sum of 4 uniforms).
double HashNormal(uint64_t h) {
  double s = 0.0;
  for (int k = 0; k < 4; ++k) s += static_cast<double>((h >> (16 * k)) & 0xFFFF) * (1.0 / 65536.0);
  return (s - 2.0) * 1.7320508075688772;
}

// Linear radiance of the ground at a point.
Eigen::Vector3d ShadeGround(const Terrain& terrain, const ShadowMap& shadow,
                            const Eigen::Vector3d& sun, const Eigen::Vector3d& p,
                            double footprint_m, const RenderOptions& o) {
  double bx = 0.0, by = 0.0;
  const Eigen::Vector3d albedo =
      terrain.AlbedoAt(p.x(), p.y(), footprint_m, o.bump ? &bx : nullptr, o.bump ? &by : nullptr);
  Eigen::Vector3d n = terrain.NormalAt(p.x(), p.y());
  if (o.bump) {
    // n ~ (-h_x, -h_y, 1): add the bump slope to the heightfield slope.
    n = Eigen::Vector3d(n.x() / n.z() - bx, n.y() / n.z() - by, 1.0).normalized();
  }
  const double lambert = std::max(0.0, n.dot(sun));
  const double light = o.ambient + (1.0 - o.ambient) * shadow.At(p.x(), p.y()) * lambert;
  return o.exposure * light * albedo;
}

// Gamma-encodes a linear radiance (B, G, R order from R, G, B) to 8 bits with the frame's tone
// curve and sensor noise; `pixel_key` identifies the pixel in the noise hash.
void EncodePixel(const Eigen::Vector3d& linear, const RenderOptions& o, const GammaTable& gamma,
                 uint64_t noise_seed, uint64_t pixel_key, cv::Vec3b* out) {
  for (int k = 0; k < 3; ++k) {
    double v = gamma(linear[2 - k]);  // OpenCV stores B, G, R.
    if (o.gamma_power != 1.0) v = 255.0 * std::pow(v * (1.0 / 255.0), o.gamma_power);
    if (o.noise_sigma_dn > 0.0) {
      const uint64_t h = Hash3(noise_seed, pixel_key, k);
      v += o.noise_sigma_dn * HashNormal(h);
    }
    (*out)[k] = static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L));
  }
}

}  // namespace

RenderOptions ExposureChange::Apply(const RenderOptions& base) const {
  RenderOptions o = base;
  o.exposure *= gain;
  o.gamma_power *= gamma_power;
  return o;
}

ExposureChange DrawExposureChange(double jitter, uint64_t seed) {
  ExposureChange c;
  if (jitter <= 0.0) return c;
  c.gain = 1.0 + jitter * (2.0 * HashToUnit(Hash3(seed, 0xE1, 0)) - 1.0);
  c.gamma_power = 1.0 + 0.1 * jitter * (2.0 * HashToUnit(Hash3(seed, 0xE1, 1)) - 1.0);
  return c;
}

Status SunAngles::Check() const {
  if (!(elevation_deg > 0.0) || elevation_deg > 90.0) {
    return Status::InvalidArgument("sun: elevation_deg must be in (0, 90]");
  }
  if (!std::isfinite(azimuth_deg)) return Status::InvalidArgument("sun: azimuth_deg not finite");
  return Status::Ok();
}

Eigen::Vector3d SunAngles::Direction() const {
  const double az = azimuth_deg * kDegToRad, el = elevation_deg * kDegToRad;
  return {std::sin(az) * std::cos(el), std::cos(az) * std::cos(el), std::sin(el)};
}

ShadowMap ShadowMap::Compute(const Terrain& terrain, const SunAngles& sun) {
  ShadowMap m;
  m.nx_ = terrain.nx();
  m.ny_ = terrain.ny();
  m.cell_ = terrain.cell_m();
  m.sun_ = sun;
  m.lit_.assign(static_cast<size_t>(m.nx_) * m.ny_, 255);
  const Eigen::Vector3d s = sun.Direction();
  const double lift = 0.25 * terrain.cell_m();  // Avoids self-intersection at the start vertex.
  cv::parallel_for_(cv::Range(0, m.ny_), [&](const cv::Range& rows) {
    for (int j = rows.start; j < rows.end; ++j) {
      for (int i = 0; i < m.nx_; ++i) {
        const Eigen::Vector3d o(i * m.cell_, j * m.cell_, terrain.VertexHeight(i, j) + lift);
        double t = 0.0;
        // Only the terrain (not the outer plane) can occlude: the sun is above the horizon.
        if (terrain.Intersect(o, s, 1e-6, 1e6, &t)) m.lit_[static_cast<size_t>(j) * m.nx_ + i] = 0;
      }
    }
  });
  return m;
}

double ShadowMap::At(double x, double y) const {
  const double fx = x / cell_, fy = y / cell_;
  if (fx < 0.0 || fy < 0.0 || fx > nx_ - 1 || fy > ny_ - 1) return 1.0;
  const int i = std::min(static_cast<int>(fx), nx_ - 2),
            j = std::min(static_cast<int>(fy), ny_ - 2);
  const double u = fx - i, v = fy - j;
  const size_t a = static_cast<size_t>(j) * nx_ + i, c = a + nx_;
  return ((1 - u) * (1 - v) * lit_[a] + u * (1 - v) * lit_[a + 1] + (1 - u) * v * lit_[c] +
          u * v * lit_[c + 1]) *
         (1.0 / 255.0);
}

Status RenderOptions::Check() const {
  if (samples_per_axis < 1 || samples_per_axis > 8) {
    return Status::InvalidArgument("render: samples_per_axis must be in [1, 8]");
  }
  if (ambient < 0.0 || ambient >= 1.0) return Status::InvalidArgument("render: ambient in [0, 1)");
  if (!(exposure > 0.0)) return Status::InvalidArgument("render: exposure must be > 0");
  if (noise_sigma_dn < 0.0) return Status::InvalidArgument("render: noise_sigma_dn must be >= 0");
  if (!(gamma_power >= 0.5) || gamma_power > 2.0) {
    return Status::InvalidArgument("render: gamma_power must be in [0.5, 2]");
  }
  return Status::Ok();
}

RenderResult RenderPerspective(const Terrain& terrain, const ShadowMap& shadow,
                               const CameraModel& camera, const Pose& cam_from_world,
                               const RenderOptions& options, uint64_t noise_seed) {
  return RenderMotionBlurred(terrain, shadow, camera, {cam_from_world}, options, noise_seed);
}

RenderResult RenderMotionBlurred(const Terrain& terrain, const ShadowMap& shadow,
                                 const CameraModel& camera, const std::vector<Pose>& exposure_poses,
                                 const RenderOptions& options, uint64_t noise_seed) {
  assert(!exposure_poses.empty());
  RenderResult result;
  result.image.create(camera.height, camera.width, CV_8UC3);
  if (options.want_world_points) result.world_points.create(camera.height, camera.width, CV_32FC3);
  std::vector<Eigen::Vector3d> centres;
  std::vector<Eigen::Matrix3d> world_from_cams;
  for (const Pose& p : exposure_poses) {
    centres.push_back(p.Centre());
    world_from_cams.push_back(p.q.conjugate().toRotationMatrix());
  }
  const size_t middle = exposure_poses.size() / 2;
  const double inv_poses = 1.0 / static_cast<double>(exposure_poses.size());
  const Eigen::Vector3d sun = shadow.sun().Direction();
  const int ss = options.samples_per_axis;
  const double inv_ss = 1.0 / ss;
  const double pixel_angle = 1.0 / std::max(camera.fx, camera.fy);
  const GammaTable& gamma = Gamma();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  cv::parallel_for_(cv::Range(0, camera.height), [&](const cv::Range& rows) {
    for (int r = rows.start; r < rows.end; ++r) {
      cv::Vec3b* out = result.image.ptr<cv::Vec3b>(r);
      for (int c = 0; c < camera.width; ++c) {
        Eigen::Vector3d total = Eigen::Vector3d::Zero();
        for (size_t e = 0; e < centres.size(); ++e) {
          const Eigen::Vector3d& centre = centres[e];
          const Eigen::Matrix3d& world_from_cam = world_from_cams[e];
          Eigen::Vector3d sum = Eigen::Vector3d::Zero();
          for (int sy = 0; sy < ss; ++sy) {
            for (int sx = 0; sx < ss; ++sx) {
              // Sample positions in COLMAP pixel coordinates (pixel (c, r) spans [c, c+1)).
              const Eigen::Vector2d px(c + (sx + 0.5) * inv_ss, r + (sy + 0.5) * inv_ss);
              const Eigen::Vector3d d = world_from_cam * camera.UnprojectToRay(px);
              double t = 0.0;
              if (!terrain.Intersect(centre, d, 1e-4, 1e5, &t)) {
                // Sky brightens a little towards the horizon.
                sum += kSky * (0.85 + 0.3 * (1.0 - std::clamp(d.z(), 0.0, 1.0)));
                continue;
              }
              const Eigen::Vector3d p = centre + t * d;
              const Eigen::Vector3d n = terrain.NormalAt(p.x(), p.y());
              const double footprint = t * pixel_angle * inv_ss / std::max(0.25, -n.dot(d));
              sum += ShadeGround(terrain, shadow, sun, p, footprint, options);
            }
          }
          sum *= inv_ss * inv_ss;
          if (centres.size() == 1) {
            total = sum;
          } else {
            total += sum * inv_poses;
          }
        }
        EncodePixel(total, options, gamma, noise_seed, static_cast<uint64_t>(r) * 65536u + c,
                    &out[c]);
        if (options.want_world_points) {
          const Eigen::Vector2d px(c + 0.5, r + 0.5);
          const Eigen::Vector3d d = world_from_cams[middle] * camera.UnprojectToRay(px);
          double t = 0.0;
          cv::Vec3f& wp = result.world_points.at<cv::Vec3f>(r, c);
          if (terrain.Intersect(centres[middle], d, 1e-4, 1e5, &t)) {
            const Eigen::Vector3d p = centres[middle] + t * d;
            wp = cv::Vec3f(static_cast<float>(p.x()), static_cast<float>(p.y()),
                           static_cast<float>(p.z()));
          } else {
            wp = cv::Vec3f(nan, nan, nan);
          }
        }
      }
    }
  });
  return result;
}

cv::Mat RenderOrthophoto(const Terrain& terrain, const ShadowMap& shadow, double x0_m,
                         double y_top_m, double gsd_m, int cols, int rows,
                         const RenderOptions& options, uint64_t noise_seed) {
  cv::Mat image(rows, cols, CV_8UC3);
  const Eigen::Vector3d sun = shadow.sun().Direction();
  const int ss = options.samples_per_axis;
  const double inv_ss = 1.0 / ss;
  const GammaTable& gamma = Gamma();
  cv::parallel_for_(cv::Range(0, rows), [&](const cv::Range& range) {
    for (int r = range.start; r < range.end; ++r) {
      cv::Vec3b* out = image.ptr<cv::Vec3b>(r);
      for (int c = 0; c < cols; ++c) {
        Eigen::Vector3d sum = Eigen::Vector3d::Zero();
        for (int sy = 0; sy < ss; ++sy) {
          for (int sx = 0; sx < ss; ++sx) {
            const double x = x0_m + (c + (sx + 0.5) * inv_ss) * gsd_m;
            const double y = y_top_m - (r + (sy + 0.5) * inv_ss) * gsd_m;
            const Eigen::Vector3d p(x, y, terrain.HeightAt(x, y));
            sum += ShadeGround(terrain, shadow, sun, p, gsd_m * inv_ss, options);
          }
        }
        sum *= inv_ss * inv_ss;
        EncodePixel(sum, options, gamma, noise_seed, static_cast<uint64_t>(r) * 1048576u + c,
                    &out[c]);
      }
    }
  });
  return image;
}

}  // namespace sim
}  // namespace helimap
