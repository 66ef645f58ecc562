// After `colmap mapper`: one map with every image that can be registered, and the reason for each
// image that cannot.
//
// CompleteModels() runs two passes over the mapper's output:
//   merge   several models, each placed in the ENU frame by its GPS (model_merge.h), united; the
//           matches between their images triangulated (colmap point_triangulator, poses fixed)
//           and the whole bundle-adjusted (colmap bundle_adjuster). Without GPS (or with too few
//           fixes) a model cannot be placed; its images go to the rescue pass.
//   rescue  every image not in the map gets extra pairs (its nearest images by GPS, or every image
//           when there is no GPS and the survey is small), matched and verified, and the mapper
//           continues from the map (colmap mapper --input_path) with a lower registration
//           threshold. The map is replaced only when the rescue registered more images.
// ExplainUnregistered() then names, for each image left out, why: no pairs, pairs but no verified
// geometry, verified but not registered, or a model that could not be placed.
#pragma once

#include <functional>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "base/status.h"
#include "colmap_io/database.h"
#include "mapbuilder/colmap_runner.h"
#include "mapbuilder/model_merge.h"
#include "mapbuilder/pair_matching.h"

namespace helimap {
namespace mapbuilder {

// Options of CompleteModels().
struct CompletionOptions {
  bool merge = true;                       // Merge models that GPS places in one frame.
  bool rescue = true;                      // Second pass for images the map does not hold.
  int rescue_neighbors = 16;               // With GPS: nearest images (by GPS) per left-out image.
  int rescue_exhaustive_max_images = 400;  // Without GPS: pair left-out images with every image
                                           // up to this survey size (0 = never).
  int rescue_abs_pose_min_num_inliers = 15;  // Mapper's registration threshold in the rescue.
  int rescue_min_num_inliers = 15;           // Verification inliers of a rescue pair.
  Status Check() const;
};

// What CompleteModels() needs from the pipeline.
struct CompletionInput {
  std::string database_path;
  std::string image_root;
  std::string work_dir;             // Outputs go to work_dir/complete/.
  std::vector<MapperModel> models;  // The mapper's models, largest first.
  int num_images = 0;               // Database images, ids 1..num_images.
  GpsLookup gps_enu;                // By database image id.
  // Loads the features of every database image (index u = id - 1), for the rescue's matching.
  std::function<Expected<MatchingImages>()> load_images;
  PairMatchingOptions matching;   // As the matching stage.
  MapperOptions mapper;           // As the mapper stage.
  geo::Sim3RobustOptions georef;  // Placing models by GPS.
  int min_gps_images = 3;         // Fixes a model needs to be placed.
};

// What CompleteModels() did.
struct CompletionResult {
  std::string model_dir;                   // The final model (one reconstruction).
  std::vector<ModelPlacement> placements;  // Per mapper model (one entry when there was one).
  bool merged = false;                     // Two or more models were merged.
  int registered_mapper = 0;               // Images in the largest mapper model.
  int registered_merged = 0;               // After the merge (== registered_mapper without).
  int registered_final = 0;                // After the rescue.
  long long rescue_pairs = 0;              // New pairs matched by the rescue.
  long long rescue_verified = 0;           // Of them verified.
  bool rescue_ran = false;
  std::string rescue_failure;               // Why the rescue's mapper failed ("" when it did not).
  std::map<uint32_t, int> mapper_model_of;  // Database image id -> mapper model that held it.
};

// Runs the merge and rescue passes (see the file comment). Errors: COLMAP failing, unreadable
// models; a rescue that fails keeps the map it started from (logged, not an error).
Expected<CompletionResult> CompleteModels(const CompletionInput& input,
                                          const CompletionOptions& options);

// Why an image is not in the final map, by database image id, for every id in 1..num_images not in
// `registered`. `model_of` gives the mapper model that held an image (absent = none).
Expected<std::map<uint32_t, std::string>> ExplainUnregistered(
    const colmap::Database& db, int num_images, const std::set<uint32_t>& registered,
    const std::map<uint32_t, int>& model_of, const std::vector<ModelPlacement>& placements);

}  // namespace mapbuilder
}  // namespace helimap
