// Mission extracts: a smaller, self-contained package with only the tiles along a planned
// traverse (a bounding box, or a corridor = polyline + buffer), their landmarks, the images they
// reference (with the keypoints those landmarks' tracks use) and the elevation grid over them.
// The tile grid is kept unchanged, so tile (col, row) and TileOfPoint() mean the same in the
// extract as in the full package; tiles outside the region are simply absent.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "base/status.h"
#include "featuredb/map_data.h"
#include "tiler/tiling.h"

namespace helimap::tiler {

// A planned traverse: a polyline in the map frame (x, y metres).
struct Corridor {
  std::vector<std::array<double, 2>> points_m;  // At least one point.
};

// Reads a GeoJSON file with a LineString (or a Feature / FeatureCollection holding LineStrings,
// MultiLineStrings or Points; all their vertices are concatenated per line). Coordinates are
// [lon_deg, lat_deg(, alt)] on the package's ellipsoid when `geo.has_geo`, converted through the
// GeoFrame (altitude ignored, map z = 0 plane used); when the file has a top-level
// "helimap_frame": "map" member, or the package is not geo-registered, coordinates are map-frame
// [x_m, y_m]. Errors name the file.
Expected<std::vector<Corridor>> ReadCorridorGeoJson(const std::string& path,
                                                    const featuredb::GeoFrame& geo);

// Distance from the rectangle `box` (closed) to the segment a-b (0 when they touch), metres.
double BoxSegmentDistance(const Box2& box, const std::array<double, 2>& a,
                          const std::array<double, 2>& b);

// Indices into package.tiles of the tiles whose core comes within `buffer_m` of any corridor
// segment (a one-point corridor is a point), ascending.
std::vector<size_t> TilesAlongCorridors(const featuredb::MapPackage& package,
                                        const std::vector<Corridor>& corridors, double buffer_m);

// Indices into package.tiles of the tiles whose core intersects `box`, ascending.
std::vector<size_t> TilesInBox(const featuredb::MapPackage& package, const Box2& box);

// A new package with only `tile_indices` of `package` (which must be valid). InvalidArgument for
// an out-of-range index, FailedPrecondition for an empty selection.
Expected<featuredb::MapPackage> ExtractTiles(const featuredb::MapPackage& package,
                                             const std::vector<size_t>& tile_indices);

// Map-frame (x, y) of a geodetic point through `geo` (z of the map point on the map plane z = 0
// is not solved for; the ENU up offset is ignored, which is exact for a level map frame).
// Wraps featuredb::GeoFrameConverter; NaN when `geo` is local or fails GeoFrame::Check().
std::array<double, 2> MapXyFromGeodetic(const featuredb::GeoFrame& geo, double lat_deg,
                                        double lon_deg, double alt_m);

// Geodetic (lat, lon, alt) of a map-frame point through `geo` (NaN as above).
std::array<double, 3> GeodeticFromMap(const featuredb::GeoFrame& geo, double x_m, double y_m,
                                      double z_m);

}  // namespace helimap::tiler
