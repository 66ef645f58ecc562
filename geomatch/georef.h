// Geo-referencing of a map image: the affine `world_from_pixel` that the simulator writes beside
// its orbital image and orthophoto (and the tiler beside its orthomosaic, as `map_from_pixel`),
// and an optional geodetic origin of the world frame, so that a path on the map image can be
// reported in map metres and in latitude / longitude.
//
//   x = a*u + b*v + c,  y = d*u + e*v + f      (u, v) COLMAP pixels, (x, y) world/map metres.
//
// World frame (docs/coordinate_frames.md): x east, y north, z up. When a geo origin is known, the
// world frame is the local East-North-Up frame at (lat, lon, alt) on the origin's ellipsoid, and
// GeodeticFromEnu() converts exactly through featuredb/geodesy.h (closed-form ECEF, iterated
// Bowring inverse), without GeographicLib so that the rover build stays light.
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <optional>
#include <string>

#include "base/status.h"

namespace helimap::geomatch {

// A geodetic origin: world (0, 0, 0) is the point (lat, lon, alt) on the ellipsoid (a, f), and
// the world axes are East, North, Up there.
struct GeoOrigin {
  std::string ellipsoid = "WGS84";  // Ellipsoid name, for the record.
  double a_m = 6378137.0;           // Semi-major axis, metres; > 0.
  double f = 1.0 / 298.257223563;   // Flattening; in [0, 1).
  double lat_deg = 0.0;             // Geodetic latitude of the origin, degrees.
  double lon_deg = 0.0;             // Longitude of the origin, degrees east.
  double alt_m = 0.0;               // Ellipsoidal height of the origin, metres.

  // Rejects a_m <= 0, f outside [0, 1) and |lat| > 90, naming the field.
  Status Check() const;
};

// Geodetic coordinates of the ENU point (e, n, u) metres relative to `origin` (NaN when
// origin.Check() fails).
void GeodeticFromEnu(const GeoOrigin& origin, double e_m, double n_m, double u_m, double* lat_deg,
                     double* lon_deg, double* alt_m);
// Inverse of GeodeticFromEnu().
void EnuFromGeodetic(const GeoOrigin& origin, double lat_deg, double lon_deg, double alt_m,
                     double* e_m, double* n_m, double* u_m);

// How pixels of one map image relate to the world.
struct MapGeoref {
  std::array<double, 6> world_from_pixel = {1, 0, 0, 0, 1, 0};  // {a, b, c, d, e, f}, see above.
  std::optional<GeoOrigin> geo_origin;  // Set when the world frame is geo-referenced.

  // World x/y (metres) of COLMAP pixel `p`.
  cv::Point2d WorldFromPixel(const cv::Point2d& p) const;
  // COLMAP pixel of world point `w`; false when the affine is singular.
  bool PixelFromWorld(const cv::Point2d& w, cv::Point2d* p) const;
  // Metres per pixel: sqrt(|a*e - b*d|).
  double GsdM() const;
};

// Parses a geo-reference JSON: an object with "world_from_pixel" (or "map_from_pixel") = six
// numbers and, optionally, "geo_origin" in the simulator's scene.json form
// ({"ellipsoid":{"name","a","f"},"lat","lon","alt"} or null). `origin` names the file in errors.
Expected<MapGeoref> ParseGeorefJson(const std::string& json_text, const std::string& origin);
// Reads and parses the file at `path`.
Expected<MapGeoref> ReadGeorefJson(const std::string& path);

// Looks for the geo-reference of map image `image_path`: "<dir>/<stem>.json", then
// "<image_path>.json". Returns nullopt when neither exists, an error when one exists but is bad.
Expected<std::optional<MapGeoref>> FindGeorefBeside(const std::string& image_path);

// Reads "geo_origin" from a simulator scene.json (NotFound when it is null or absent).
Expected<GeoOrigin> ReadGeoOriginFromSceneJson(const std::string& path);

}  // namespace helimap::geomatch
