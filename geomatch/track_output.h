// What a tracked flight becomes on disk: the path as CSV and GeoJSON (in map-image pixels, and in
// world metres and geodetic coordinates when the map image is geo-referenced), optional
// smoothing, and a PNG of the path drawn on the map image with the per-frame inlier counts.
// Failed frames are listed with their reason and never get an invented position.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "geomatch/georef.h"
#include "geomatch/tracking.h"

namespace helimap::geomatch {

// One frame of the output path.
struct PathPoint {
  FrameResult frame;              // The tracker's result (raw position in frame.position_px).
  cv::Point2d position_px{0, 0};  // Path position (smoothed when asked), COLMAP pixels.
  bool has_world = false;         // World metres known (map image geo-referenced).
  cv::Point2d world_m{0, 0};      // World/map x, y, metres.
  bool has_geodetic = false;      // Geodetic coordinates known (geo origin known).
  double lat_deg = 0, lon_deg = 0, alt_m = 0;  // Of the ground point (world z = 0).
};

// Builds the path of `frames`: positions of successful frames, smoothed by a centred running
// median over the successful frames whose index is within `smooth_half_window` (0 = no
// smoothing), then geo-referenced with `georef` when given. Failed frames keep has_world false.
std::vector<PathPoint> BuildPath(const std::vector<FrameResult>& frames, int smooth_half_window,
                                 const MapGeoref* georef);

// CSV with header
// `frame,name,time_s,success,failure,features,matches,inliers,u_px,v_px,raw_u_px,raw_v_px,x_m,y_m,
//  lat_deg,lon_deg,alt_m`; unknown values are empty fields.
std::string PathToCsv(const std::vector<PathPoint>& path);

// A GeoJSON FeatureCollection: one LineString of the successful path, then one Point feature per
// frame (geometry null for failed frames) with the frame's figures as properties. Coordinates are
// [lon, lat] when geodetic, else [x_m, y_m] when geo-referenced, else [u_px, v_px];
// the collection's "helimap_coordinates" member says which ("geodetic", "map" or "pixel").
std::string PathToGeoJson(const std::vector<PathPoint>& path);

// The map image (converted to 8-bit BGR) with the path drawn: a polyline through successful
// frames, a dot per frame coloured by inlier count and the count written beside it, and a legend
// with the success count. InvalidArgument for an unsupported image.
Expected<cv::Mat> DrawPath(const cv::Mat& map_image, const std::vector<PathPoint>& path);

// Encodes `image` as PNG and writes it atomically to `path`.
Status WritePng(const std::string& path, const cv::Mat& image);

}  // namespace helimap::geomatch
