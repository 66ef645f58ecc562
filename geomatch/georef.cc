#include "geomatch/georef.h"

#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <vector>

#include "base/file_util.h"
#include "featuredb/geodesy.h"

namespace helimap::geomatch {
namespace {

// The ENU frame of `g`; an error for an origin that fails Check().
Expected<featuredb::EnuFrame> WorldFrame(const GeoOrigin& g) {
  featuredb::Ellipsoid e;
  e.name = g.ellipsoid;
  e.a_m = g.a_m;
  e.f = g.f;
  return featuredb::EnuFrame::Create(e, {g.lat_deg, g.lon_deg, g.alt_m});
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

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

Status GeoOrigin::Check() const { return WorldFrame(*this).status().WithContext("GeoOrigin"); }

void GeodeticFromEnu(const GeoOrigin& origin, double e_m, double n_m, double u_m, double* lat_deg,
                     double* lon_deg, double* alt_m) {
  const auto frame = WorldFrame(origin);
  const featuredb::Geodetic g =
      frame.ok() ? frame->FromEnu({e_m, n_m, u_m}) : featuredb::Geodetic{kNaN, kNaN, kNaN};
  *lat_deg = g.lat_deg;
  *lon_deg = g.lon_deg;
  *alt_m = g.alt_m;
}

void EnuFromGeodetic(const GeoOrigin& origin, double lat_deg, double lon_deg, double alt_m,
                     double* e_m, double* n_m, double* u_m) {
  const auto frame = WorldFrame(origin);
  const featuredb::Vec3 enu =
      frame.ok() ? frame->ToEnu({lat_deg, lon_deg, alt_m}) : featuredb::Vec3{kNaN, kNaN, kNaN};
  *e_m = enu[0];
  *n_m = enu[1];
  *u_m = enu[2];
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
