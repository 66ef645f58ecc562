// The orthomosaic: the registered aerial images projected onto the elevation model and blended,
// on a north-up grid of the map's x/y plane, plus the per-tile orthophoto patches.
//
// For every mosaic pixel the ground point (x, y, DEM(x, y)) is projected into every image whose
// footprint covers it (camera_projection.h, with the images' distortion); the colours are blended
// with feathering weights that fall to zero at each image's border (w = min(1, d / feather)^2, d
// the distance to the nearest image edge in pixels), which hides seams and exposure steps.
// Occlusion by relief is not modelled (a DEM from landmarks is smooth; nadir surveys see little
// occlusion).
//
// Pixel (c, r) (0-based) shows map point (x0 + (c + 0.5) gsd, y_top - (r + 0.5) gsd), so in COLMAP
// pixel convention x = gsd*u + x0, y = -gsd*v + y_top: map_from_pixel = {gsd, 0, x0, 0, -gsd,
// y_top}. Memory is bounded: the mosaic is built in square blocks with a small image cache.
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <string>

#include "base/status.h"
#include "featuredb/map_data.h"
#include "tiler/tiling.h"

namespace helimap::tiler {

struct OrthoOptions {
  double gsd_m = 0.0;       // Ground sample distance, metres per pixel; 0 = median aerial GSD.
  Box2 region;              // Map region to cover; empty = the DEM's extent.
  int block_px = 1024;      // Side of the processing blocks, pixels; >= 64.
  int image_cache = 24;     // Decoded aerial images kept in memory; >= 1.
  double feather_px = 0.0;  // Feathering ramp, image pixels; 0 = 1/8 of the smaller image side.
  long long max_pixels = 400LL << 20;  // Refuse larger mosaics (raise gsd_m); > 0.
  Status Check() const;
};

// A north-up orthomosaic. `bgr` is CV_8UC3 (OpenCV channel order), `alpha` CV_8U (255 where at
// least one image covers the pixel, 0 elsewhere).
struct Orthomosaic {
  cv::Mat bgr;
  cv::Mat alpha;
  double x0_m = 0.0;       // Map x of the left edge of column 0, metres.
  double y_top_m = 0.0;    // Map y of the top edge of row 0, metres.
  double gsd_m = 0.0;      // Metres per pixel.
  size_t images_used = 0;  // Images that contributed at least one pixel.

  // {gsd, 0, x0, 0, -gsd, y_top}: x = a*u + b*v + c, y = d*u + e*v + f, (u, v) COLMAP pixels.
  std::array<double, 6> map_from_pixel() const { return {gsd_m, 0.0, x0_m, 0.0, -gsd_m, y_top_m}; }
};

// The median over images of the ground sample distance at the image centre: depth of the DEM
// point seen at the principal ray / focal length. FailedPrecondition without images.
Expected<double> MedianAerialGsd(const featuredb::MapPackage& package,
                                 const featuredb::ElevationModel& dem);

// Builds the orthomosaic from the aerial images in `image_dir` (package image names are relative
// to it). NotFound / InvalidArgument naming the image for a missing or unreadable image or one
// whose size differs from its camera; FailedPrecondition when no image covers the region.
Expected<Orthomosaic> BuildOrthomosaic(const featuredb::MapPackage& package,
                                       const featuredb::ElevationModel& dem,
                                       const std::string& image_dir, const OrthoOptions& options);

// Crops the mosaic to each tile's core bounds (expanded by `margin_m`), encodes it ("png" with an
// alpha channel, or "jpg" without) and stores it in Tile::ortho_patch with ortho_format and
// map_from_pixel. Tiles outside the mosaic get no patch.
Status AttachOrthoPatches(const Orthomosaic& mosaic, const std::string& format, double margin_m,
                          featuredb::MapPackage* package);

// The region of `mosaic` covering map box `box` (whole pixels), clamped to the mosaic; the
// returned x0/y_top describe the crop. Empty mats when there is no overlap.
Orthomosaic CropOrthomosaic(const Orthomosaic& mosaic, const Box2& box);

}  // namespace helimap::tiler
