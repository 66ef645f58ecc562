#include "geomatch/georef.h"

#include <cmath>
#include <nlohmann/json.hpp>
#include <vector>

#include "base/file_util.h"

namespace helimap::geomatch {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

void EcefFromGeodetic(const GeoOrigin& g, double lat_deg, double lon_deg, double alt_m,
                      double xyz[3]) {
  const double e2 = g.f * (2.0 - g.f);
  const double lat = lat_deg * kDegToRad, lon = lon_deg * kDegToRad;
  const double n = g.a_m / std::sqrt(1.0 - e2 * std::sin(lat) * std::sin(lat));
  xyz[0] = (n + alt_m) * std::cos(lat) * std::cos(lon);
  xyz[1] = (n + alt_m) * std::cos(lat) * std::sin(lon);
  xyz[2] = (n * (1.0 - e2) + alt_m) * std::sin(lat);
}

// Iterative inverse (converges to ~1e-12 rad in a few steps for any height near the surface).
void GeodeticFromEcef(const GeoOrigin& g, const double xyz[3], double* lat_deg, double* lon_deg,
                      double* alt_m) {
  const double e2 = g.f * (2.0 - g.f);
  const double p = std::hypot(xyz[0], xyz[1]);
  const double lon = std::atan2(xyz[1], xyz[0]);
  double lat = std::atan2(xyz[2], p * (1.0 - e2));
  double h = 0.0;
  for (int i = 0; i < 10; ++i) {
    const double s = std::sin(lat);
    const double n = g.a_m / std::sqrt(1.0 - e2 * s * s);
    h = std::abs(std::cos(lat)) > 1e-9 ? p / std::cos(lat) - n : std::abs(xyz[2]) - n * (1 - e2);
    lat = std::atan2(xyz[2], p * (1.0 - e2 * n / (n + h)));
  }
  *lat_deg = lat / kDegToRad;
  *lon_deg = lon / kDegToRad;
  *alt_m = h;
}

Expected<GeoOrigin> ParseGeoOrigin(const nlohmann::json& j, const std::string& origin) {
  if (!j.is_object()) return Status::InvalidArgument(origin + ": geo_origin must be an object");
  GeoOrigin g;
  try {
    g.lat_deg = j.at("lat").get<double>();
    g.lon_deg = j.at("lon").get<double>();
    g.alt_m = j.value("alt", 0.0);
    if (j.contains("ellipsoid") && j["ellipsoid"].is_object()) {
      const nlohmann::json& e = j["ellipsoid"];
      g.ellipsoid = e.value("name", std::string("unnamed"));
      g.a_m = e.at("a").get<double>();
      g.f = e.at("f").get<double>();
    }
  } catch (const nlohmann::json::exception& e) {
    return Status::InvalidArgument(origin + ": bad geo_origin: " + e.what());
  }
  HELIMAP_RETURN_IF_ERROR(g.Check().WithContext(origin));
  return g;
}

}  // namespace

Status GeoOrigin::Check() const {
  if (!(a_m > 0.0)) return Status::InvalidArgument("GeoOrigin.a_m must be > 0");
  if (!(f >= 0.0 && f < 1.0)) return Status::InvalidArgument("GeoOrigin.f must be in [0, 1)");
  if (!(std::abs(lat_deg) <= 90.0)) {
    return Status::InvalidArgument("GeoOrigin.lat_deg must be in [-90, 90]");
  }
  if (!std::isfinite(lon_deg) || !std::isfinite(alt_m)) {
    return Status::InvalidArgument("GeoOrigin.lon_deg and alt_m must be finite");
  }
  return Status::Ok();
}

void GeodeticFromEnu(const GeoOrigin& origin, double e_m, double n_m, double u_m, double* lat_deg,
                     double* lon_deg, double* alt_m) {
  double o[3];
  EcefFromGeodetic(origin, origin.lat_deg, origin.lon_deg, origin.alt_m, o);
  const double lat = origin.lat_deg * kDegToRad, lon = origin.lon_deg * kDegToRad;
  const double sl = std::sin(lat), cl = std::cos(lat), so = std::sin(lon), co = std::cos(lon);
  // ecef = o + R^T enu with the rows of R being the East, North, Up unit vectors in ECEF.
  const double xyz[3] = {o[0] - so * e_m - sl * co * n_m + cl * co * u_m,
                         o[1] + co * e_m - sl * so * n_m + cl * so * u_m,
                         o[2] + cl * n_m + sl * u_m};
  GeodeticFromEcef(origin, xyz, lat_deg, lon_deg, alt_m);
}

void EnuFromGeodetic(const GeoOrigin& origin, double lat_deg, double lon_deg, double alt_m,
                     double* e_m, double* n_m, double* u_m) {
  double o[3], p[3];
  EcefFromGeodetic(origin, origin.lat_deg, origin.lon_deg, origin.alt_m, o);
  EcefFromGeodetic(origin, lat_deg, lon_deg, alt_m, p);
  const double d[3] = {p[0] - o[0], p[1] - o[1], p[2] - o[2]};
  const double lat = origin.lat_deg * kDegToRad, lon = origin.lon_deg * kDegToRad;
  const double sl = std::sin(lat), cl = std::cos(lat), so = std::sin(lon), co = std::cos(lon);
  *e_m = -so * d[0] + co * d[1];
  *n_m = -sl * co * d[0] - sl * so * d[1] + cl * d[2];
  *u_m = cl * co * d[0] + cl * so * d[1] + sl * d[2];
}

cv::Point2d MapGeoref::WorldFromPixel(const cv::Point2d& p) const {
  const auto& g = world_from_pixel;
  return {g[0] * p.x + g[1] * p.y + g[2], g[3] * p.x + g[4] * p.y + g[5]};
}

bool MapGeoref::PixelFromWorld(const cv::Point2d& w, cv::Point2d* p) const {
  const auto& g = world_from_pixel;
  const double det = g[0] * g[4] - g[1] * g[3];
  if (std::abs(det) < 1e-300) return false;
  const double dx = w.x - g[2], dy = w.y - g[5];
  p->x = (g[4] * dx - g[1] * dy) / det;
  p->y = (-g[3] * dx + g[0] * dy) / det;
  return true;
}

double MapGeoref::GsdM() const {
  const auto& g = world_from_pixel;
  return std::sqrt(std::abs(g[0] * g[4] - g[1] * g[3]));
}

Expected<MapGeoref> ParseGeorefJson(const std::string& json_text, const std::string& origin) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(json_text);
  } catch (const nlohmann::json::exception& e) {
    return Status::InvalidArgument(origin + ": not valid JSON: " + e.what());
  }
  if (!j.is_object()) return Status::InvalidArgument(origin + ": expected a JSON object");
  const char* key = j.contains("world_from_pixel") ? "world_from_pixel" : "map_from_pixel";
  if (!j.contains(key)) {
    return Status::InvalidArgument(origin + ": no \"world_from_pixel\" (or \"map_from_pixel\")");
  }
  const nlohmann::json& a = j[key];
  if (!a.is_array() || a.size() != 6) {
    return Status::InvalidArgument(origin + ": \"" + key + "\" must be an array of 6 numbers");
  }
  MapGeoref g;
  for (size_t i = 0; i < 6; ++i) {
    if (!a[i].is_number()) {
      return Status::InvalidArgument(origin + ": \"" + key + "\"[" + std::to_string(i) +
                                     "] is not a number");
    }
    g.world_from_pixel[i] = a[i].get<double>();
    if (!std::isfinite(g.world_from_pixel[i])) {
      return Status::InvalidArgument(origin + ": \"" + key + "\" has a non-finite value");
    }
  }
  if (!(g.GsdM() > 0.0)) return Status::InvalidArgument(origin + ": singular " + key);
  if (j.contains("geo_origin") && !j["geo_origin"].is_null()) {
    HELIMAP_ASSIGN_OR_RETURN(GeoOrigin o, ParseGeoOrigin(j["geo_origin"], origin));
    g.geo_origin = o;
  }
  return g;
}

Expected<MapGeoref> ReadGeorefJson(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(path));
  return ParseGeorefJson(text, path);
}

Expected<std::optional<MapGeoref>> FindGeorefBeside(const std::string& image_path) {
  const size_t slash = image_path.find_last_of('/');
  const size_t dot = image_path.find_last_of('.');
  std::vector<std::string> candidates;
  if (dot != std::string::npos && (slash == std::string::npos || dot > slash)) {
    candidates.push_back(image_path.substr(0, dot) + ".json");
  }
  candidates.push_back(image_path + ".json");
  for (const std::string& c : candidates) {
    if (!PathExists(c)) continue;
    HELIMAP_ASSIGN_OR_RETURN(MapGeoref g, ReadGeorefJson(c));
    return std::optional<MapGeoref>(g);
  }
  return std::optional<MapGeoref>();
}

Expected<GeoOrigin> ReadGeoOriginFromSceneJson(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(path));
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    return Status::InvalidArgument(path + ": not valid JSON: " + e.what());
  }
  if (!j.is_object() || !j.contains("geo_origin") || j["geo_origin"].is_null()) {
    return Status::NotFound(path + ": no geo_origin (the scene is not geo-tagged)");
  }
  return ParseGeoOrigin(j["geo_origin"], path);
}

}  // namespace helimap::geomatch
