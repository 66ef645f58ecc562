// A gridded elevation model (DEM) of the map from its landmarks, by robust interpolation:
//   1. each cell takes the median height of the landmarks inside it (robust to a stray point);
//   2. a cell whose median departs from the median of its 5x5 neighbourhood by more than
//      `outlier_k` robust standard deviations (1.4826 * MAD of the neighbourhood, at least
//      `min_outlier_dev_m`) is discarded, which removes isolated mis-triangulated points;
//   3. empty cells are filled from their filled neighbours, ring by ring (each pass averages the
//      3x3 neighbours already known), so holes get a smooth membrane-like surface.
// The grid is in the map frame (featuredb::ElevationModel: cell centres, heights in metres).
#pragma once

#include <vector>

#include "base/status.h"
#include "featuredb/map_data.h"
#include "tiler/tiling.h"

namespace helimap::tiler {

struct ElevationOptions {
  // Cell spacing, metres; 0 derives it from the landmark density: 2 * sqrt(area / landmarks)
  // (about four landmarks per cell), at least 0.02 m.
  double cell_size_m = 0.0;
  double margin_m = 0.0;            // Extra border around the landmark extent, metres; >= 0.
  double outlier_k = 3.0;           // Robust deviations for the outlier test; > 0.
  double min_outlier_dev_m = 0.05;  // Floor of the robust deviation, metres; > 0.
  int max_cells = 64 << 20;         // Refuse grids larger than this; > 0.
  Status Check() const;
};

// Builds the DEM over `region` (empty: the landmark extent plus margin). FailedPrecondition without
// landmarks in the region; InvalidArgument for bad options or a too-large grid.
Expected<featuredb::ElevationModel> BuildElevationModel(
    const std::vector<featuredb::Landmark>& landmarks, const ElevationOptions& options,
    const Box2& region = Box2());

// Bilinear height at (x, y), clamped to the grid's edge cells outside it; NaN when the
// neighbouring cells are unknown.
double ElevationAt(const featuredb::ElevationModel& dem, double x_m, double y_m);

// The sub-grid of `dem` covering `box` (cells whose centres are within one cell of it).
featuredb::ElevationModel CropElevation(const featuredb::ElevationModel& dem, const Box2& box);

}  // namespace helimap::tiler
