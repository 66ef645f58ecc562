// Geo-tagging for the simulator: the world frame's origin is placed at a geodetic point, world axes
// are local East-North-Up there, and world points convert to latitude/longitude/height on an
// ellipsoid (Earth WGS84 or the Mars IAU 2000 ellipsoid). Self-contained (no GeographicLib) so that
// the simulator keeps its small dependency set; exact to well below a millimetre over kilometres.
#pragma once

#include <Eigen/Core>
#include <string>

#include "base/status.h"

namespace helimap {
namespace sim {

// A reference ellipsoid: semi-major axis a (metres) and flattening f.
struct Ellipsoid {
  std::string name = "WGS84";
  double a_m = 6378137.0;
  double f = 1.0 / 298.257223563;

  static Ellipsoid Wgs84();
  // IAU 2000 Mars ellipsoid: a = 3396.19 km, b = 3376.20 km.
  static Ellipsoid Mars2000();
  // "wgs84" | "mars".
  static Expected<Ellipsoid> FromName(const std::string& name);
};

// The geodetic origin of the world frame: world (0, 0, 0) is at (lat, lon, alt); world x, y, z are
// East, North, Up there.
struct GeoOrigin {
  Ellipsoid ellipsoid;
  double lat_deg = 34.2006;  // Default: near JPL's Mars Yard, Pasadena.
  double lon_deg = -118.1713;
  double alt_m = 350.0;
};

// Earth-centred, Earth-fixed coordinates of a geodetic point.
Eigen::Vector3d GeodeticToEcef(const Ellipsoid& e, double lat_deg, double lon_deg, double alt_m);
// Inverse of GeodeticToEcef (iterative, converges to < 1e-9 m).
void EcefToGeodetic(const Ellipsoid& e, const Eigen::Vector3d& ecef, double* lat_deg,
                    double* lon_deg, double* alt_m);

// World (ENU at the origin) -> geodetic, and back.
void WorldToGeodetic(const GeoOrigin& origin, const Eigen::Vector3d& world, double* lat_deg,
                     double* lon_deg, double* alt_m);
Eigen::Vector3d GeodeticToWorld(const GeoOrigin& origin, double lat_deg, double lon_deg,
                                double alt_m);

}  // namespace sim
}  // namespace helimap
