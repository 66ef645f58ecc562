// Spatial tiling of a map package: a regular grid over the map's x/y (ground) plane, with an
// overlap margin so that a query near a tile edge finds its landmarks in one tile.
//
// Tile (col, row) of a featuredb::TileGrid has the half-open "core" bounds
//   [origin_x + col*W, origin_x + (col+1)*W) x [origin_y + row*H, origin_y + (row+1)*H);
// every map point lies in exactly one core. A tile *holds* every landmark inside its core expanded
// by the overlap margin on all four sides (closed bounds), so a landmark near an edge is held by up
// to four tiles, and a query position in a tile's core finds every landmark within `overlap_m` of
// it in that one tile. An image belongs to every tile whose expanded bounds its ground footprint
// touches.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <utility>
#include <vector>

#include "base/status.h"
#include "featuredb/map_data.h"

namespace helimap::tiler {

// An axis-aligned rectangle of the map's x/y plane, metres. Empty when min > max.
struct Box2 {
  double min_x = 1, min_y = 1, max_x = 0, max_y = 0;

  bool empty() const { return min_x > max_x || min_y > max_y; }
  // Closed containment.
  bool Contains(double x, double y) const {
    return x >= min_x && x <= max_x && y >= min_y && y <= max_y;
  }
  // Closed intersection test (touching boxes intersect).
  bool Intersects(const Box2& o) const {
    return !empty() && !o.empty() && min_x <= o.max_x && o.min_x <= max_x && min_y <= o.max_y &&
           o.min_y <= max_y;
  }
  // Grown by `margin_m` on every side.
  Box2 Expanded(double margin_m) const {
    return {min_x - margin_m, min_y - margin_m, max_x + margin_m, max_y + margin_m};
  }
  // Grows to include (x, y).
  void Extend(double x, double y);
  void Extend(const Box2& o);
};

// (col, row) of a tile.
using TileCoord = std::pair<uint32_t, uint32_t>;

// Grid over `extent` with tiles of `tile_size_x_m` x `tile_size_y_m` metres: the origin is the
// extent's minimum corner and the grid has floor(extent / size) + 1 tiles per axis, so the whole
// closed extent lies inside the cores. InvalidArgument for an empty extent, sizes <= 0, or more
// than 2^20 tiles.
Expected<featuredb::TileGrid> MakeTileGrid(const Box2& extent, double tile_size_x_m,
                                           double tile_size_y_m);

// Core bounds of tile (col, row) (the upper edges belong to the next tile).
Box2 TileBounds(const featuredb::TileGrid& grid, uint32_t col, uint32_t row);

// The tile whose core contains (x, y), or nullopt outside the grid. This is the tile a localizer
// loads for a position estimate.
std::optional<TileCoord> TileOfPoint(const featuredb::TileGrid& grid, double x_m, double y_m);

// Every tile whose core expanded by `overlap_m` contains (x, y) (closed bounds), in row-major
// order. These are the tiles that hold a landmark at (x, y).
std::vector<TileCoord> TilesHoldingPoint(const featuredb::TileGrid& grid, double x_m, double y_m,
                                         double overlap_m);

// Every tile whose core expanded by `overlap_m` intersects `box`, in row-major order.
std::vector<TileCoord> TilesIntersectingBox(const featuredb::TileGrid& grid, const Box2& box,
                                            double overlap_m);

// The x/y bounding box of the landmark positions (empty without landmarks).
Box2 LandmarkExtent(const std::vector<featuredb::Landmark>& landmarks);

// The ground footprint of `image`: the bounding box of (a) its image border (16 points per side)
// cast onto the plane z = ground_z_m and (b) the landmarks it observes (`landmark_index_by_id`
// maps landmark id -> index in package.landmarks). Rays that do not hit the plane in front of the
// camera are skipped. NotFound if the image's camera is missing; Unsupported camera models fail.
Expected<Box2> ImageFootprint(const featuredb::MapPackage& package,
                              const featuredb::MapImage& image, double ground_z_m);

// The median landmark z of the package (0 without landmarks), used as the ground plane height.
double MedianLandmarkHeight(const featuredb::MapPackage& package);

// The median over images of the footprint's width and height, metres; (0, 0) without images.
Expected<std::array<double, 2>> MedianFootprintSize(const featuredb::MapPackage& package);

}  // namespace helimap::tiler
