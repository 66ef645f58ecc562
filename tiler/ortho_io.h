// Writing an orthomosaic (orthomosaic.h) in three forms:
//   - a tiled (256 x 256), mip-mapped RGBA TIFF through OpenImageIO (each level half the previous,
//     down to one tile), for viewers and the localizer's tooling;
//   - a folder of XYZ web-map tiles DIR/{z}/{x}/{y}.png|jpg (z = 0 is the whole mosaic in one tile,
//     the highest z is full resolution; x to the east, y down/south), with DIR/index.html, a
//     self-contained viewer (no network), and DIR/tiles.json describing the georeference;
//   - when the package is geo-registered, a GeoTIFF (libgeotiff) that GIS tools place at the right
//     spot: on Earth (WGS84) in the local UTM zone (EPSG 326zz / 327zz, via GeographicLib), on
//     Mars (or any other ellipsoid) in a user-defined geographic CRS on the package ellipsoid (for
//     Mars 2000: a = 3396190 m, 1/f = 169.894447, east longitudes, geodetic latitude, which is
//     ESRI:104905 "GCS_Mars_2000"; docs/tiler.md explains IAU_2015:49900). The raster-to-model
//     transform is an affine ModelTransformationTag fitted to the exact map -> CRS conversion (the
//     fit residual is reported and is far below a pixel over a survey-sized area).
// Every file is written to a temporary name and renamed into place.
#pragma once

#include <string>

#include "base/status.h"
#include "featuredb/map_data.h"
#include "tiler/orthomosaic.h"

namespace helimap::tiler {

// Writes the tiled, mip-mapped TIFF. Returns the number of MIP levels written.
Expected<int> WriteTiledTiff(const Orthomosaic& mosaic, const std::string& path);

// What WriteXyzTiles() wrote.
struct XyzSummary {
  int max_zoom = 0;  // Highest zoom level (full resolution).
  size_t tiles = 0;  // Tile files written (fully transparent tiles are skipped).
};

// Writes the XYZ tile folder (created if needed) with `format` "png" (with alpha) or "jpg".
Expected<XyzSummary> WriteXyzTiles(const Orthomosaic& mosaic, const std::string& dir,
                                   const std::string& format, int tile_px = 256);

// Figures of a GeoTIFF write.
struct GeoTiffSummary {
  std::string crs;             // e.g. "EPSG:32611" or "user-defined geographic (Mars2000)".
  double fit_residual_px = 0;  // Largest residual of the affine fit, pixels.
};

// Writes the GeoTIFF; FailedPrecondition when `geo.has_geo` is false.
Expected<GeoTiffSummary> WriteGeoTiff(const Orthomosaic& mosaic, const featuredb::GeoFrame& geo,
                                      const std::string& path);

}  // namespace helimap::tiler
