// Landmark summarization: which landmarks a tile keeps and which descriptor represents each.
//
// Each step trades map size for localization recall (bench/tiler measures both):
//   1. keep landmarks whose track has at least `min_track_length` observations (a landmark seen
//      once or twice is often a mismatch or a view-specific blob);
//   2. one representative descriptor per landmark: the medoid of its track, i.e. the observation
//      descriptor with the smallest summed distance to the track's other descriptors (robust to an
//      outlier observation, unlike the mean, and still a real descriptor);
//   3. a cap per tile keeping the landmarks that score highest on a blend of how often they were
//      observed and how distinctive their descriptor is (distance to the nearest other landmark
//      descriptor of the tile: a descriptor close to another one fails Lowe's ratio test).
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <unordered_map>
#include <vector>

#include "base/status.h"
#include "featuredb/map_data.h"
#include "features/feature_extractor.h"

namespace helimap::tiler {

// How landmarks are summarized.
struct SummarizeOptions {
  int min_track_length = 2;        // Drop landmarks with fewer observations; >= 0 (0/1 keep all).
  bool medoid_descriptor = true;   // Replace each landmark's descriptor by its track medoid.
  int max_medoid_track = 64;       // Evenly subsample longer tracks for the medoid; >= 2.
  int max_landmarks_per_tile = 0;  // Cap per tile (0 = no cap); >= 0.
  // Score of the cap: (1 - w) * observation-count rank + w * distinctiveness rank, ranks in [0, 1].
  double distinctiveness_weight = 0.5;

  // Rejects negative counts, max_medoid_track < 2, a weight outside [0, 1]; names the field.
  Status Check() const;
};

// The features-library descriptor type and OpenCV matrix type of a package's descriptor rows.
features::DescriptorType ToFeaturesType(featuredb::DescriptorType type);

// Wraps (copies) `rows` descriptor rows of `config` into a matrix: CV_32F with dim columns for
// float32, CV_8U with dim (uint8) or dim/8 (binary) columns.
cv::Mat DescriptorMatrix(const featuredb::FeatureConfig& config, const uint8_t* rows, size_t count);

// Distance between two descriptor rows: Euclidean for float32 and uint8, Hamming for binary.
double DescriptorDistance(const featuredb::FeatureConfig& config, const uint8_t* a,
                          const uint8_t* b);

// The medoid of `landmark`'s track descriptors (looked up in `package.images`; `image_index_by_id`
// maps image id -> index), subsampled evenly to `max_track` observations. A track of 0 elements
// returns the landmark's own descriptor. NotFound for a track element outside the package.
Expected<std::vector<uint8_t>> TrackMedoid(
    const featuredb::MapPackage& package, const featuredb::Landmark& landmark,
    const std::unordered_map<uint32_t, size_t>& image_index_by_id, int max_track);

// Chooses at most `options.max_landmarks_per_tile` of `candidates` (indices into
// package.landmarks) by the score in SummarizeOptions; returns them sorted ascending. All
// candidates are returned when there is no cap or they fit under it. Deterministic (ties by index).
Expected<std::vector<uint32_t>> SelectTileLandmarks(const featuredb::MapPackage& package,
                                                    const std::vector<uint32_t>& candidates,
                                                    const SummarizeOptions& options);

}  // namespace helimap::tiler
