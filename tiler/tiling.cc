#include "tiler/tiling.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <unordered_map>

#include "tiler/camera_projection.h"

namespace helimap::tiler {

using featuredb::TileGrid;

void Box2::Extend(double x, double y) {
  if (empty()) {
    min_x = max_x = x;
    min_y = max_y = y;
    return;
  }
  min_x = std::min(min_x, x), max_x = std::max(max_x, x);
  min_y = std::min(min_y, y), max_y = std::max(max_y, y);
}

void Box2::Extend(const Box2& o) {
  if (o.empty()) return;
  Extend(o.min_x, o.min_y);
  Extend(o.max_x, o.max_y);
}

Expected<TileGrid> MakeTileGrid(const Box2& extent, double tile_size_x_m, double tile_size_y_m) {
  if (extent.empty()) return Status::InvalidArgument("tile grid: the map extent is empty");
  if (!(tile_size_x_m > 0) || !(tile_size_y_m > 0) || !std::isfinite(tile_size_x_m) ||
      !std::isfinite(tile_size_y_m)) {
    return Status::InvalidArgument("tile grid: tile size must be > 0 metres");
  }
  const double cols = std::floor((extent.max_x - extent.min_x) / tile_size_x_m) + 1;
  const double rows = std::floor((extent.max_y - extent.min_y) / tile_size_y_m) + 1;
  if (cols * rows > double(1 << 20)) {
    return Status::InvalidArgument("tile grid: " + std::to_string(cols * rows) +
                                   " tiles; use a larger --tile-size");
  }
  TileGrid g;
  g.origin_x_m = extent.min_x;
  g.origin_y_m = extent.min_y;
  g.tile_size_x_m = tile_size_x_m;
  g.tile_size_y_m = tile_size_y_m;
  g.num_cols = static_cast<uint32_t>(cols);
  g.num_rows = static_cast<uint32_t>(rows);
  return g;
}

Box2 TileBounds(const TileGrid& g, uint32_t col, uint32_t row) {
  return {g.origin_x_m + col * g.tile_size_x_m, g.origin_y_m + row * g.tile_size_y_m,
          g.origin_x_m + (col + 1.0) * g.tile_size_x_m,
          g.origin_y_m + (row + 1.0) * g.tile_size_y_m};
}

std::optional<TileCoord> TileOfPoint(const TileGrid& g, double x_m, double y_m) {
  if (!std::isfinite(x_m) || !std::isfinite(y_m)) return std::nullopt;
  const double c = std::floor((x_m - g.origin_x_m) / g.tile_size_x_m);
  const double r = std::floor((y_m - g.origin_y_m) / g.tile_size_y_m);
  if (c < 0 || r < 0 || c >= g.num_cols || r >= g.num_rows) return std::nullopt;
  return TileCoord{static_cast<uint32_t>(c), static_cast<uint32_t>(r)};
}

std::vector<TileCoord> TilesIntersectingBox(const TileGrid& g, const Box2& box, double overlap_m) {
  std::vector<TileCoord> out;
  if (box.empty() || g.num_cols == 0 || g.num_rows == 0) return out;
  // Candidate range from the box grown by the overlap, then the exact closed test per tile (the
  // floor() arithmetic alone would miss a box that exactly touches a tile's expanded edge).
  const Box2 grown = box.Expanded(overlap_m);
  const auto lo = [](double v, double o, double s) { return std::floor((v - o) / s) - 1; };
  const double c0 = std::max(0.0, lo(grown.min_x, g.origin_x_m, g.tile_size_x_m));
  const double r0 = std::max(0.0, lo(grown.min_y, g.origin_y_m, g.tile_size_y_m));
  const double c1 = std::min(g.num_cols - 1.0, lo(grown.max_x, g.origin_x_m, g.tile_size_x_m) + 2);
  const double r1 = std::min(g.num_rows - 1.0, lo(grown.max_y, g.origin_y_m, g.tile_size_y_m) + 2);
  for (double r = r0; r <= r1; ++r) {
    for (double c = c0; c <= c1; ++c) {
      const auto col = static_cast<uint32_t>(c), row = static_cast<uint32_t>(r);
      if (TileBounds(g, col, row).Expanded(overlap_m).Intersects(box)) out.emplace_back(col, row);
    }
  }
  return out;
}

std::vector<TileCoord> TilesHoldingPoint(const TileGrid& g, double x_m, double y_m,
                                         double overlap_m) {
  return TilesIntersectingBox(g, Box2{x_m, y_m, x_m, y_m}, overlap_m);
}

Box2 LandmarkExtent(const std::vector<featuredb::Landmark>& landmarks) {
  Box2 b;
  for (const auto& l : landmarks) b.Extend(l.position[0], l.position[1]);
  return b;
}

double MedianLandmarkHeight(const featuredb::MapPackage& package) {
  if (package.landmarks.empty()) return 0.0;
  std::vector<double> z;
  z.reserve(package.landmarks.size());
  for (const auto& l : package.landmarks) z.push_back(l.position[2]);
  std::nth_element(z.begin(), z.begin() + z.size() / 2, z.end());
  return z[z.size() / 2];
}

Expected<Box2> ImageFootprint(const featuredb::MapPackage& package,
                              const featuredb::MapImage& image, double ground_z_m) {
  const featuredb::Camera* camera = nullptr;
  for (const auto& c : package.cameras) {
    if (c.camera_id == image.camera_id) camera = &c;
  }
  if (camera == nullptr) {
    return Status::NotFound("image '" + image.name + "': camera " +
                            std::to_string(image.camera_id) + " is not in the package");
  }
  HELIMAP_ASSIGN_OR_RETURN(
      PosedCamera cam, PosedCamera::Create(*camera, image.cam_from_map_q, image.cam_from_map_t));
  Box2 box;
  constexpr int kPerSide = 16;
  const double w = cam.width(), h = cam.height();
  for (int side = 0; side < 4; ++side) {
    for (int k = 0; k < kPerSide; ++k) {
      const double s = double(k) / kPerSide;
      const Eigen::Vector2d px = side == 0   ? Eigen::Vector2d(s * w, 0)
                                 : side == 1 ? Eigen::Vector2d(w, s * h)
                                 : side == 2 ? Eigen::Vector2d(w - s * w, h)
                                             : Eigen::Vector2d(0, h - s * h);
      const Eigen::Vector3d d = cam.RayDirection(px);
      if (std::abs(d.z()) < 1e-9) continue;
      const double t = (ground_z_m - cam.centre().z()) / d.z();
      if (!(t > 0)) continue;
      const Eigen::Vector3d p = cam.centre() + t * d;
      box.Extend(p.x(), p.y());
    }
  }
  // The observed landmarks cover relief the plane misses (and oblique views whose rays miss it).
  std::unordered_map<uint64_t, size_t> index_by_id;
  bool any = false;
  for (const auto& kp : image.keypoints) any |= kp.landmark_id != featuredb::kNoLandmark;
  if (any) {
    index_by_id.reserve(package.landmarks.size());
    for (size_t i = 0; i < package.landmarks.size(); ++i) {
      index_by_id[package.landmarks[i].landmark_id] = i;
    }
    for (const auto& kp : image.keypoints) {
      if (kp.landmark_id == featuredb::kNoLandmark) continue;
      auto it = index_by_id.find(kp.landmark_id);
      if (it == index_by_id.end()) continue;
      const auto& p = package.landmarks[it->second].position;
      box.Extend(p[0], p[1]);
    }
  }
  return box;
}

Expected<std::array<double, 2>> MedianFootprintSize(const featuredb::MapPackage& package) {
  if (package.images.empty()) return std::array<double, 2>{0, 0};
  const double z = MedianLandmarkHeight(package);
  std::vector<double> ws, hs;
  for (const auto& image : package.images) {
    HELIMAP_ASSIGN_OR_RETURN(Box2 b, ImageFootprint(package, image, z));
    if (b.empty()) continue;
    ws.push_back(b.max_x - b.min_x);
    hs.push_back(b.max_y - b.min_y);
  }
  if (ws.empty()) return std::array<double, 2>{0, 0};
  std::nth_element(ws.begin(), ws.begin() + ws.size() / 2, ws.end());
  std::nth_element(hs.begin(), hs.begin() + hs.size() / 2, hs.end());
  return std::array<double, 2>{ws[ws.size() / 2], hs[hs.size() / 2]};
}

}  // namespace helimap::tiler
