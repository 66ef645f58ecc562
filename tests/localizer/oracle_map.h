// An "oracle" map package built from a simulated scene's ground truth, for the localizer's
// end-to-end tests and benchmarks while (and besides) the real map builder exists.
//
// What a real copter-generated map holds is aerial poses from SfM, keypoints and descriptors from
// the shared extractor, and landmarks triangulated from feature tracks. The oracle replaces only
// the estimation parts with the truth, so that a localizer failure on it is the localizer's fault:
//   - poses: the scene's true aerial cam_from_world (aerial/poses.csv);
//   - features: extracted from the aerial stills with the shared extractor (the same code and
//     options the rover uses, taken from the package's FeatureConfig);
//   - 3-D points: every keypoint's ray cast into the true DEM (truth/dem.tiff);
//   - tracks: keypoint i of image a and keypoint k of image b are the same landmark when the
//     ray-cast point of i projects within `track_radius_px` of k, both ray-cast points agree within
//     `max_point_gap_m` (so occluded points do not join), the scales agree and (optionally) the
//     descriptors are close; tracks are the connected components (union-find). A landmark's
//     position is the mean of its track's points and its descriptor the track's medoid.
//   - elevation: the DEM resampled to `elevation_cell_m`.
// Reads the scene folder layout of docs/simulator.md; writes one .hmap atomically.
#pragma once

#include <string>

#include "base/status.h"
#include "features/feature_extractor.h"

namespace helimap {
namespace localizer {
namespace testing {

struct OracleMapOptions {
  // Extractor of the map (and so of the rover): the map builder's CLI defaults (SURF, Hessian
  // threshold 1000, up to 6000 features, global luma equalization).
  features::FeatureExtractor::Options features = DefaultFeatures();
  int image_stride = 1;           // Use every Nth aerial still (1 = all).
  int min_track_length = 2;       // Keypoints seen in fewer images are not landmarks (as SfM).
  double track_radius_px = 1.5;   // Reprojection radius for joining a track, pixels.
  double max_point_gap_m = 0.02;  // Both keypoints' ray-cast points within this, metres.
  double max_scale_ratio = 1.6;   // Keypoint sizes (after the image scale) within this factor.
  double max_descriptor_distance = 0.0;  // L2 (float) / Hamming (binary) cap; 0 = no cap.
  double elevation_cell_m = 0.05;        // Cell of the stored elevation model, metres; 0 = none.
  Status Check() const;

  static features::FeatureExtractor::Options DefaultFeatures();
};

struct OracleMapSummary {
  int images = 0;
  int keypoints = 0;
  int landmarks = 0;
  double mean_track_length = 0.0;
  double seconds = 0.0;
};

// Builds the oracle package of the scene under `scene_dir` and writes it to `package_path`.
// Errors name the scene file that is missing or malformed.
Expected<OracleMapSummary> BuildOracleMap(const std::string& scene_dir,
                                          const std::string& package_path,
                                          const OracleMapOptions& options);

}  // namespace testing
}  // namespace localizer
}  // namespace helimap
