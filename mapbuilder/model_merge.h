// Putting the mapper's models into one frame.
//
// COLMAP's incremental mapper starts a new model when registration stops (a gap in the survey, a
// stretch of weak texture), and returns them as separate reconstructions with their own arbitrary
// frames. Where the images carry GPS, each model can be placed in the survey's local ENU frame by
// a robust similarity (geo_registration.h) and the models united into one reconstruction; the map
// builder then triangulates the matches that bridge them (colmap point_triangulator, poses fixed)
// and bundle-adjusts the whole (colmap bundle_adjuster), so that the seams are tied by shared
// landmarks wherever the images matched, and held by the GPS where they did not.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "base/status.h"
#include "colmap_io/model.h"
#include "mapbuilder/geo_registration.h"

namespace helimap {
namespace mapbuilder {

// GPS position of a database image in the local ENU frame (metres), or nullopt.
using GpsLookup = std::function<std::optional<Eigen::Vector3d>(uint32_t image_id)>;

// The robust GPS similarity of one model: enu_from_model and its residuals. FailedPrecondition
// when fewer than `min_gps_images` of its registered images have GPS, or the fit fails. Levelled
// by the model's own up direction when options.vertical_weight < 1 (as the georef stage).
Expected<geo::Sim3RobustResult> FitModelToGps(const colmap::Reconstruction& model,
                                              const GpsLookup& gps_enu,
                                              const geo::Sim3RobustOptions& options,
                                              int min_gps_images);

// Applies target_from_model to every pose and landmark of `model` in place.
void TransformReconstruction(const geo::Sim3& target_from_model, colmap::Reconstruction* model);

// How one mapper model took part in a merge.
struct ModelPlacement {
  int model = 0;             // Index in the mapper output (0 = largest).
  long long num_images = 0;  // Registered images before merging.
  int num_gps = 0;           // Of them with GPS.
  bool placed = false;       // Placed in the common frame and merged.
  double gps_rms_m = 0.0;    // RMS of the placing fit over its inliers, metres.
  std::string reason;        // Why not placed ("" when placed).
};

// The united reconstruction (in the ENU frame) and what became of each model.
struct MergedModels {
  colmap::Reconstruction merged;
  std::vector<ModelPlacement> placements;  // One per input model, in input order.
  int num_placed = 0;
};

// Places every model by FitModelToGps and unites those placed: cameras from the first (largest)
// model that has them, images with their poses in ENU, landmarks renumbered from 1 with the
// images' observations rewritten. An image registered in two models (COLMAP never does this)
// keeps the first. FailedPrecondition when fewer than one model can be placed.
Expected<MergedModels> MergeModelsInGpsFrame(const std::vector<colmap::Reconstruction>& models,
                                             const GpsLookup& gps_enu,
                                             const geo::Sim3RobustOptions& options,
                                             int min_gps_images);

}  // namespace mapbuilder
}  // namespace helimap
