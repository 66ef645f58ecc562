// Geo-tagging for the simulator: the world frame's origin is placed at a geodetic point, world axes
// are local East-North-Up there, and world points convert to latitude/longitude/height on an
// ellipsoid (Earth WGS84 or the Mars IAU 2000 ellipsoid). Thin Eigen wrappers over the project's
// one geodesy implementation, featuredb/geodesy.h (no GeographicLib; < 1e-6 m everywhere).
#pragma once

#include <Eigen/Core>
#include <string>

#include "base/status.h"
#include "featuredb/map_data.h"

namespace helimap {
namespace sim {

// A reference ellipsoid: semi-major axis a (metres) and flattening f (featuredb::Ellipsoid's
// fields), with the simulator's presets.
struct Ellipsoid : featuredb::Ellipsoid {
  static Ellipsoid Wgs84();
  // IAU 2000 Mars ellipsoid: a = 3396.19 km, b = 3376.20 km exactly (f = (a - b) / a).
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
// Inverse of GeodeticToEcef (featuredb::GeodeticFromEcef, < 1e-6 m).
void EcefToGeodetic(const Ellipsoid& e, const Eigen::Vector3d& ecef, double* lat_deg,
                    double* lon_deg, double* alt_m);

// World (ENU at the origin) -> geodetic, and back. An invalid origin (|lat| > 90, a bad ellipsoid)
// gives NaN results.
void WorldToGeodetic(const GeoOrigin& origin, const Eigen::Vector3d& world, double* lat_deg,
                     double* lon_deg, double* alt_m);
Eigen::Vector3d GeodeticToWorld(const GeoOrigin& origin, double lat_deg, double lon_deg,
                                double alt_m);

}  // namespace sim
}  // namespace helimap
