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
#include "colmap_io/database.h"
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

// 3-D to 3-D correspondences between two models through the verified matches of their images:
// keypoint k of image i (in `a`) matched to keypoint l of image j (in `b`), both observations of
// landmarks, pairs landmark A with landmark B. Each landmark pair appears once, weighted by the
// number of matches that voted for it (`votes`).
struct BridgeCorrespondences {
  std::vector<Eigen::Vector3d> in_a, in_b;
  std::vector<int> votes;
};

// Collects the bridges between `a` and `b` from the database's two-view geometries.
Expected<BridgeCorrespondences> FindBridges(const colmap::Database& db,
                                            const colmap::Reconstruction& a,
                                            const colmap::Reconstruction& b);

// a_from_b by a robust similarity over the bridges (inlier distance `inlier_fraction` of the
// median spacing of a's camera centres). FailedPrecondition with fewer than `min_inliers`
// agreeing bridges.
Expected<geo::Sim3RobustResult> AlignByBridges(const BridgeCorrespondences& bridges,
                                               const colmap::Reconstruction& a,
                                               double inlier_fraction, int min_inliers);

// How one mapper model took part in a merge.
struct ModelPlacement {
  int model = 0;             // Index in the mapper output (0 = largest).
  long long num_images = 0;  // Registered images before merging.
  int num_gps = 0;           // Of them with GPS.
  bool placed = false;       // Placed in the common frame and merged.
  double gps_rms_m = 0.0;    // RMS of the placing fit over its inliers, metres.
  std::string placed_by;     // "reference" (the first), "bridges" (shared matches) or "gps".
  int num_bridges = 0;       // Agreeing bridge correspondences when placed by bridges.
  std::string reason;        // Why not placed ("" when placed).
};

// The united reconstruction (in the ENU frame) and what became of each model.
struct MergedModels {
  colmap::Reconstruction merged;
  std::vector<ModelPlacement> placements;  // One per input model, in input order.
  int num_placed = 0;
};

// Options of MergeModels().
struct MergeOptions {
  geo::Sim3RobustOptions gps;           // Placing a model by its GPS (metres).
  int min_gps_images = 3;               // Fixes a model needs to be placed by GPS.
  double bridge_inlier_fraction = 0.1;  // Bridge inlier distance / median camera spacing.
  int min_bridges = 12;                 // Agreeing bridges to place a model by them.
};

// Unites the models in one frame. The first (largest) model is the reference: in the ENU frame
// when its GPS places it, else in its own frame. Every other model is placed by its bridges to
// what has been united so far (when `db` is given and enough bridges agree: exact to the
// landmarks' precision, and the only way without GPS), else by its GPS. Cameras come from the
// first model that has them, landmarks are renumbered from 1 with the images' observations
// rewritten; an image registered in two models (COLMAP never does this) keeps the first.
Expected<MergedModels> MergeModels(const std::vector<colmap::Reconstruction>& models,
                                   const GpsLookup& gps_enu, const colmap::Database* db,
                                   const MergeOptions& options);

// MergeModels without bridges: every model placed by its GPS; the reference must be too
// (FailedPrecondition when no model can be placed).
Expected<MergedModels> MergeModelsInGpsFrame(const std::vector<colmap::Reconstruction>& models,
                                             const GpsLookup& gps_enu,
                                             const geo::Sim3RobustOptions& options,
                                             int min_gps_images);

}  // namespace mapbuilder
}  // namespace helimap
