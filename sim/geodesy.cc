#include "sim/geodesy.h"

#include <cmath>

namespace helimap {
namespace sim {
namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

// Rows are the East, North, Up unit vectors at (lat, lon) in ECEF.
Eigen::Matrix3d EnuFromEcef(double lat_deg, double lon_deg) {
  const double sl = std::sin(lat_deg * kDeg), cl = std::cos(lat_deg * kDeg);
  const double so = std::sin(lon_deg * kDeg), co = std::cos(lon_deg * kDeg);
  Eigen::Matrix3d r;
  r << -so, co, 0.0, -sl * co, -sl * so, cl, cl * co, cl * so, sl;
  return r;
}

}  // namespace

Ellipsoid Ellipsoid::Wgs84() { return Ellipsoid{"WGS84", 6378137.0, 1.0 / 298.257223563}; }

Ellipsoid Ellipsoid::Mars2000() {
  return Ellipsoid{"Mars2000", 3396190.0, (3396190.0 - 3376200.0) / 3396190.0};
}

Expected<Ellipsoid> Ellipsoid::FromName(const std::string& name) {
  if (name == "wgs84" || name == "WGS84") return Wgs84();
  if (name == "mars" || name == "Mars2000") return Mars2000();
  return Status::InvalidArgument("ellipsoid must be wgs84|mars, got '" + name + "'");
}

Eigen::Vector3d GeodeticToEcef(const Ellipsoid& e, double lat_deg, double lon_deg, double alt_m) {
  const double e2 = e.f * (2.0 - e.f);
  const double sl = std::sin(lat_deg * kDeg), cl = std::cos(lat_deg * kDeg);
  const double n = e.a_m / std::sqrt(1.0 - e2 * sl * sl);
  return {(n + alt_m) * cl * std::cos(lon_deg * kDeg), (n + alt_m) * cl * std::sin(lon_deg * kDeg),
          (n * (1.0 - e2) + alt_m) * sl};
}

void EcefToGeodetic(const Ellipsoid& e, const Eigen::Vector3d& p, double* lat_deg, double* lon_deg,
                    double* alt_m) {
  const double e2 = e.f * (2.0 - e.f);
  const double rho = std::hypot(p.x(), p.y());
  const double lon = std::atan2(p.y(), p.x());
  // Fixed-point iteration on latitude; converges quickly away from the poles.
  double lat = std::atan2(p.z(), rho * (1.0 - e2));
  double h = 0.0;
  for (int it = 0; it < 10; ++it) {
    const double sl = std::sin(lat);
    const double n = e.a_m / std::sqrt(1.0 - e2 * sl * sl);
    h = rho / std::cos(lat) - n;
    lat = std::atan2(p.z(), rho * (1.0 - e2 * n / (n + h)));
  }
  *lat_deg = lat / kDeg;
  *lon_deg = lon / kDeg;
  *alt_m = h;
}

void WorldToGeodetic(const GeoOrigin& o, const Eigen::Vector3d& world, double* lat_deg,
                     double* lon_deg, double* alt_m) {
  const Eigen::Vector3d origin = GeodeticToEcef(o.ellipsoid, o.lat_deg, o.lon_deg, o.alt_m);
  const Eigen::Vector3d ecef = origin + EnuFromEcef(o.lat_deg, o.lon_deg).transpose() * world;
  EcefToGeodetic(o.ellipsoid, ecef, lat_deg, lon_deg, alt_m);
}

Eigen::Vector3d GeodeticToWorld(const GeoOrigin& o, double lat_deg, double lon_deg, double alt_m) {
  const Eigen::Vector3d origin = GeodeticToEcef(o.ellipsoid, o.lat_deg, o.lon_deg, o.alt_m);
  const Eigen::Vector3d ecef = GeodeticToEcef(o.ellipsoid, lat_deg, lon_deg, alt_m);
  return EnuFromEcef(o.lat_deg, o.lon_deg) * (ecef - origin);
}

}  // namespace sim
}  // namespace helimap
