// Which image pairs to match.
//
// Matching every pair costs O(n^2); the map builder matches only pairs likely to overlap:
//  - sequential neighbours for video keyframes (each frame with the next `sequential_overlap`),
//  - spatial neighbours by GPS when most images carry a position (the k nearest by horizontal
//    distance, as COLMAP's spatial_matcher with ignore_z; GPS altitude is noisy),
//  - every pair for small sets,
//  - retrieval-style candidates otherwise: each image with the `retrieval_num_neighbors` most
//    similar ones by a bag-of-visual-words vector (TF-IDF weighted, L2-normalized word histogram
//    over a k-means vocabulary of a sample of the descriptors; Sivic & Zisserman, "Video Google",
//    ICCV 2003).
// Pairs are returned with i < j, sorted and unique.
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace mapbuilder {

enum class PairStrategy { kAuto, kExhaustive, kSequential, kSpatial, kRetrieval };

// "auto", "exhaustive", "sequential", "spatial", "retrieval".
const char* PairStrategyName(PairStrategy s);
Expected<PairStrategy> PairStrategyFromName(const std::string& name);

struct PairSelectionOptions {
  // kAuto picks by input kind, GPS and count: a video with GPS on at least half its frames (and
  // more than spatial_num_neighbors + 1 of them) spatial; else up to exhaustive_max_images
  // exhaustive; other video sequential; stills with GPS on at least half spatial; else retrieval.
  PairStrategy strategy = PairStrategy::kAuto;
  int exhaustive_max_images = 40;      // kAuto: all pairs up to this many images.
  int sequential_overlap = 8;          // Sequential: each image with the next N.
  int spatial_num_neighbors = 12;      // Spatial: k nearest by horizontal GPS distance.
  double spatial_max_distance_m = 0;   // Spatial: drop neighbours farther than this; 0 = no cap.
  int spatial_sequential_overlap = 2;  // Spatial: also the next N by capture order (cheap, robust).
  int retrieval_num_neighbors = 15;    // Retrieval: most similar N per image.
  int retrieval_vocabulary_size = 256;   // Retrieval: visual words.
  int retrieval_sample_per_image = 300;  // Retrieval: descriptors per image for the vocabulary.
  Status Check() const;
};

// What the selection knows about the images, in image order.
struct PairSelectionInput {
  int num_images = 0;
  bool is_video = false;  // Frames in temporal order.
  // ENU positions (metres) from GPS; nullopt where an image has none. Empty = no GPS at all.
  std::vector<std::optional<Eigen::Vector3d>> positions;
  // Descriptors per image (rows = features) for retrieval; may be empty unless kRetrieval.
  std::vector<cv::Mat> descriptors;
};

struct PairSelectionResult {
  std::vector<std::pair<int, int>> pairs;  // i < j, unique, sorted.
  PairStrategy strategy_used = PairStrategy::kExhaustive;
};

// Selects pairs. InvalidArgument on bad options or inconsistent input sizes.
Expected<PairSelectionResult> SelectPairs(const PairSelectionInput& input,
                                          const PairSelectionOptions& options);

// Bag-of-words vectors (one L2-normalized row per image, CV_32F) from per-image descriptors (any
// OpenCV type: float rows are used as is, uint8 rows are converted, binary rows should be passed
// unpacked). Deterministic (fixed k-means seed).
cv::Mat ComputeBowVectors(const std::vector<cv::Mat>& descriptors, int vocabulary_size,
                          int sample_per_image);

}  // namespace mapbuilder
}  // namespace helimap
