#include "tiler/extract.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <unordered_map>
#include <unordered_set>

#include "base/file_util.h"
#include "featuredb/geodesy.h"
#include "tiler/elevation.h"
#include "tiler/tiler.h"

namespace helimap::tiler {

using featuredb::GeoFrame;
using featuredb::MapPackage;

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}  // namespace

std::array<double, 2> MapXyFromGeodetic(const GeoFrame& geo, double lat_deg, double lon_deg,
                                        double alt_m) {
  const auto conv = featuredb::GeoFrameConverter::Create(geo);
  if (!conv.ok()) return {kNaN, kNaN};
  const featuredb::Vec3 map = conv->MapFromGeodetic({lat_deg, lon_deg, alt_m});
  return {map[0], map[1]};
}

std::array<double, 3> GeodeticFromMap(const GeoFrame& geo, double x_m, double y_m, double z_m) {
  const auto conv = featuredb::GeoFrameConverter::Create(geo);
  if (!conv.ok()) return {kNaN, kNaN, kNaN};
  const featuredb::Geodetic g = conv->GeodeticFromMap({x_m, y_m, z_m});
  return {g.lat_deg, g.lon_deg, g.alt_m};
}

Expected<std::vector<Corridor>> ReadCorridorGeoJson(const std::string& path, const GeoFrame& geo) {
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(path));
  nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) {
    return Status::InvalidArgument(path + ": not a GeoJSON object");
  }
  const bool map_frame =
      !geo.has_geo || (j.contains("helimap_frame") && j["helimap_frame"].is_string() &&
                       j["helimap_frame"].get<std::string>() == "map");
  std::vector<Corridor> out;
  std::string error;
  const auto point = [&](const nlohmann::json& c, Corridor* line) {
    if (!c.is_array() || c.size() < 2 || !c[0].is_number() || !c[1].is_number()) {
      error = "a position is not [x, y] numbers";
      return;
    }
    const double a = c[0].get<double>(), b = c[1].get<double>();
    if (!std::isfinite(a) || !std::isfinite(b)) {
      error = "a position is not finite";
      return;
    }
    if (map_frame) {
      line->points_m.push_back({a, b});
    } else {
      if (std::abs(b) > 90) {
        error = "latitude " + std::to_string(b) + " outside [-90, 90] (positions are [lon, lat])";
        return;
      }
      const double alt = c.size() > 2 && c[2].is_number() ? c[2].get<double>() : geo.origin_alt_m;
      line->points_m.push_back(MapXyFromGeodetic(geo, b, a, alt));
    }
  };
  std::function<void(const nlohmann::json&)> geometry = [&](const nlohmann::json& g) {
    if (!g.is_object() || !g.contains("type") || !g["type"].is_string()) {
      error = "a geometry has no type";
      return;
    }
    const std::string type = g["type"].get<std::string>();
    if (type == "Feature") {
      if (g.contains("geometry")) geometry(g["geometry"]);
      return;
    }
    if (type == "FeatureCollection") {
      if (!g.contains("features") || !g["features"].is_array()) {
        error = "FeatureCollection without features";
        return;
      }
      for (const auto& f : g["features"]) geometry(f);
      return;
    }
    if (type == "GeometryCollection") {
      for (const auto& f : g.value("geometries", nlohmann::json::array())) geometry(f);
      return;
    }
    if (!g.contains("coordinates")) {
      error = type + " without coordinates";
      return;
    }
    const nlohmann::json& c = g["coordinates"];
    if (type == "Point") {
      Corridor line;
      point(c, &line);
      out.push_back(line);
    } else if (type == "LineString" || type == "MultiPoint") {
      Corridor line;
      for (const auto& p : c) point(p, &line);
      out.push_back(line);
    } else if (type == "MultiLineString" || type == "Polygon") {
      for (const auto& l : c) {
        Corridor line;
        for (const auto& p : l) point(p, &line);
        out.push_back(line);
      }
    } else {
      error = "unsupported geometry type '" + type + "'";
    }
  };
  geometry(j);
  if (!error.empty()) return Status::InvalidArgument(path + ": " + error);
  out.erase(
      std::remove_if(out.begin(), out.end(), [](const Corridor& c) { return c.points_m.empty(); }),
      out.end());
  if (out.empty()) return Status::InvalidArgument(path + ": no LineString or Point in the file");
  return out;
}

namespace {
double PointSegmentDistance(double px, double py, const std::array<double, 2>& a,
                            const std::array<double, 2>& b) {
  const double dx = b[0] - a[0], dy = b[1] - a[1];
  const double len2 = dx * dx + dy * dy;
  double t = len2 > 0 ? ((px - a[0]) * dx + (py - a[1]) * dy) / len2 : 0;
  t = std::clamp(t, 0.0, 1.0);
  return std::hypot(px - (a[0] + t * dx), py - (a[1] + t * dy));
}
bool SegmentsIntersect(const std::array<double, 2>& p, const std::array<double, 2>& q,
                       const std::array<double, 2>& a, const std::array<double, 2>& b) {
  const auto cross = [](const std::array<double, 2>& o, const std::array<double, 2>& u,
                        const std::array<double, 2>& v) {
    return (u[0] - o[0]) * (v[1] - o[1]) - (u[1] - o[1]) * (v[0] - o[0]);
  };
  const double d1 = cross(a, b, p), d2 = cross(a, b, q), d3 = cross(p, q, a), d4 = cross(p, q, b);
  return ((d1 > 0) != (d2 > 0)) && ((d3 > 0) != (d4 > 0));
}
}  // namespace

double BoxSegmentDistance(const Box2& box, const std::array<double, 2>& a,
                          const std::array<double, 2>& b) {
  if (box.Contains(a[0], a[1]) || box.Contains(b[0], b[1])) return 0.0;
  const std::array<std::array<double, 2>, 4> c = {{{box.min_x, box.min_y},
                                                   {box.max_x, box.min_y},
                                                   {box.max_x, box.max_y},
                                                   {box.min_x, box.max_y}}};
  double d = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 4; ++k) {
    const auto& e0 = c[k];
    const auto& e1 = c[(k + 1) % 4];
    if (SegmentsIntersect(a, b, e0, e1)) return 0.0;
    d = std::min({d, PointSegmentDistance(e0[0], e0[1], a, b),
                  PointSegmentDistance(a[0], a[1], e0, e1),
                  PointSegmentDistance(b[0], b[1], e0, e1)});
  }
  return d;
}

std::vector<size_t> TilesAlongCorridors(const MapPackage& package,
                                        const std::vector<Corridor>& corridors, double buffer_m) {
  std::vector<size_t> out;
  for (size_t i = 0; i < package.tiles.size(); ++i) {
    const Box2 core = TileBounds(package.tile_grid, package.tiles[i].col, package.tiles[i].row);
    bool hit = false;
    for (const Corridor& c : corridors) {
      for (size_t k = 0; k < c.points_m.size() && !hit; ++k) {
        const auto& a = c.points_m[k];
        const auto& b = c.points_m[std::min(k + 1, c.points_m.size() - 1)];
        hit = BoxSegmentDistance(core, a, b) <= buffer_m;
      }
      if (hit) break;
    }
    if (hit) out.push_back(i);
  }
  return out;
}

std::vector<size_t> TilesInBox(const MapPackage& package, const Box2& box) {
  std::vector<size_t> out;
  for (size_t i = 0; i < package.tiles.size(); ++i) {
    if (TileBounds(package.tile_grid, package.tiles[i].col, package.tiles[i].row).Intersects(box)) {
      out.push_back(i);
    }
  }
  return out;
}

Expected<MapPackage> ExtractTiles(const MapPackage& package,
                                  const std::vector<size_t>& tile_indices_in) {
  std::vector<size_t> tile_indices = tile_indices_in;
  std::sort(tile_indices.begin(), tile_indices.end());
  tile_indices.erase(std::unique(tile_indices.begin(), tile_indices.end()), tile_indices.end());
  if (tile_indices.empty()) {
    return Status::FailedPrecondition("extract: the region touches no tile of the package");
  }
  std::set<uint32_t> landmark_set;
  std::unordered_set<uint32_t> image_set;
  for (size_t t : tile_indices) {
    if (t >= package.tiles.size()) {
      return Status::InvalidArgument("extract: tile index " + std::to_string(t) + " out of range");
    }
    const auto& tile = package.tiles[t];
    landmark_set.insert(tile.landmark_indices.begin(), tile.landmark_indices.end());
    image_set.insert(tile.image_ids.begin(), tile.image_ids.end());
  }
  MapPackage out;
  out.metadata = package.metadata;
  out.metadata.extra.emplace_back("extract.source_package_id", package.metadata.package_id);
  out.feature_config = package.feature_config;
  out.geo_frame = package.geo_frame;
  out.tile_grid = package.tile_grid;
  std::unordered_map<uint32_t, uint32_t> landmark_remap;
  std::unordered_set<uint64_t> kept_ids;
  for (uint32_t old : landmark_set) {
    if (old >= package.landmarks.size()) {
      return Status::InvalidArgument("extract: tile refers to landmark index " +
                                     std::to_string(old) + " beyond the package");
    }
    landmark_remap[old] = static_cast<uint32_t>(out.landmarks.size());
    out.landmarks.push_back(package.landmarks[old]);
    kept_ids.insert(package.landmarks[old].landmark_id);
  }
  for (auto& l : out.landmarks) {
    l.track.erase(std::remove_if(l.track.begin(), l.track.end(),
                                 [&](const featuredb::TrackElement& e) {
                                   return image_set.count(e.image_id) == 0;
                                 }),
                  l.track.end());
  }
  std::unordered_set<uint32_t> camera_set;
  for (const auto& image : package.images) {
    if (!image_set.count(image.image_id)) continue;
    out.images.push_back(image);
    camera_set.insert(image.camera_id);
    for (auto& kp : out.images.back().keypoints) {
      if (kp.landmark_id != featuredb::kNoLandmark && !kept_ids.count(kp.landmark_id)) {
        kp.landmark_id = featuredb::kNoLandmark;
      }
    }
  }
  for (const auto& c : package.cameras) {
    if (camera_set.count(c.camera_id)) out.cameras.push_back(c);
  }
  double overlap = 0;
  for (const auto& kv : package.metadata.extra) {
    if (kv.first == "tiler.overlap_m") overlap = std::atof(kv.second.c_str());
  }
  Box2 region;
  for (size_t t : tile_indices) {
    featuredb::Tile tile = package.tiles[t];
    for (uint32_t& i : tile.landmark_indices) i = landmark_remap.at(i);
    region.Extend(TileBounds(package.tile_grid, tile.col, tile.row).Expanded(overlap));
    out.tiles.push_back(std::move(tile));
  }
  // A shared codebook travels in the extract's first tile of each encoding.
  for (featuredb::Tile& tile : out.tiles) {
    if (CodebookTile(out, tile) != nullptr) continue;
    const featuredb::Tile* source = CodebookTile(package, tile);
    if (source == nullptr) {
      return Status::Corruption("extract: tile (" + std::to_string(tile.col) + ", " +
                                std::to_string(tile.row) + ") has encoding '" +
                                tile.descriptor_encoding + "' but the package has no codebook");
    }
    tile.codebook = source->codebook;
  }
  if (package.elevation) out.elevation = CropElevation(*package.elevation, region);
  return out;
}

}  // namespace helimap::tiler
