#include "features/feature_extractor.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstring>
#include <limits>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "features/detectors.h"

namespace helimap::features {
namespace {

Status OutOfRange(const std::string& field, const std::string& allowed, double value) {
  std::ostringstream message;
  message.precision(17);
  message << "FeatureExtractor::Options." << field << " must be " << allowed << ", got " << value;
  return Status::InvalidArgument(message.str());
}

// Total order used for sorting: stronger first, then position, then the other keypoint fields,
// then the descriptor bytes. Two entries that compare equal are byte-identical, so the sorted
// output does not depend on the input order.
struct FeatureOrder {
  const std::vector<cv::KeyPoint>* keypoints;
  const cv::Mat* descriptors;

  bool operator()(int a, int b) const {
    const cv::KeyPoint& ka = (*keypoints)[static_cast<size_t>(a)];
    const cv::KeyPoint& kb = (*keypoints)[static_cast<size_t>(b)];
    if (ka.response != kb.response) return ka.response > kb.response;
    if (ka.pt.y != kb.pt.y) return ka.pt.y < kb.pt.y;
    if (ka.pt.x != kb.pt.x) return ka.pt.x < kb.pt.x;
    if (ka.size != kb.size) return ka.size > kb.size;
    if (ka.angle != kb.angle) return ka.angle < kb.angle;
    if (ka.octave != kb.octave) return ka.octave < kb.octave;
    if (ka.class_id != kb.class_id) return ka.class_id < kb.class_id;
    if (descriptors->empty()) return false;
    const size_t row_bytes = descriptors->cols * descriptors->elemSize();
    return std::memcmp(descriptors->ptr(a), descriptors->ptr(b), row_bytes) < 0;
  }
};

// Grid selection: every cell first keeps up to max_features / cells of its strongest points; the
// budget left over (cells with fewer points) goes to the strongest remaining points anywhere.
std::vector<char> SelectGrid(const std::vector<cv::KeyPoint>& sorted, const cv::Size& size,
                             int max_features, int grid_cols, int grid_rows) {
  const size_t n = sorted.size();
  std::vector<char> keep(n, 0);
  const int cells = grid_cols * grid_rows;
  const int quota = std::max(1, max_features / cells);
  std::vector<int> taken(static_cast<size_t>(cells), 0);
  int kept = 0;
  for (size_t i = 0; i < n && kept < max_features; ++i) {
    const double fx = static_cast<double>(sorted[i].pt.x) / std::max(1, size.width);
    const double fy = static_cast<double>(sorted[i].pt.y) / std::max(1, size.height);
    const int cx = std::clamp(static_cast<int>(std::floor(fx * grid_cols)), 0, grid_cols - 1);
    const int cy = std::clamp(static_cast<int>(std::floor(fy * grid_rows)), 0, grid_rows - 1);
    int& count = taken[static_cast<size_t>(cy * grid_cols + cx)];
    if (count < quota) {
      ++count;
      keep[i] = 1;
      ++kept;
    }
  }
  for (size_t i = 0; i < n && kept < max_features; ++i) {
    if (!keep[i]) {
      keep[i] = 1;
      ++kept;
    }
  }
  return keep;
}

// ANMS (Brown, Szeliski & Winder 2005, eq. 5): r_i = min |x_i - x_j| over the points j with
// response_i < c * response_j. Because `sorted` is by decreasing response, those j form a prefix of
// the order that grows as i advances; the prefix is inserted into a uniform grid and r_i is found
// by a ring search, O(n) expected per point in the worst case but near constant in practice.
std::vector<char> SelectAnms(const std::vector<cv::KeyPoint>& sorted, const cv::Size& size,
                             int max_features, double robustness) {
  const size_t n = sorted.size();
  const double width = std::max(1, size.width);
  const double height = std::max(1, size.height);
  // About two points per cell when all are inserted.
  const double cell = std::max(1.0, std::sqrt(width * height / std::max<size_t>(1, n / 2)));
  const int cols = static_cast<int>(std::ceil(width / cell)) + 1;
  const int rows = static_cast<int>(std::ceil(height / cell)) + 1;
  std::vector<std::vector<int>> grid(static_cast<size_t>(cols) * rows);
  auto cell_of = [&](const cv::Point2f& p, int* cx, int* cy) {
    *cx = std::clamp(static_cast<int>(std::floor(p.x / cell)), 0, cols - 1);
    *cy = std::clamp(static_cast<int>(std::floor(p.y / cell)), 0, rows - 1);
  };
  std::vector<double> radius_sq(n, std::numeric_limits<double>::infinity());
  size_t inserted = 0;
  for (size_t i = 0; i < n; ++i) {
    // Insert every j whose response is large enough to suppress i (always j < i, never i itself).
    while (inserted < i && static_cast<double>(sorted[i].response) <
                               robustness * static_cast<double>(sorted[inserted].response)) {
      int cx = 0;
      int cy = 0;
      cell_of(sorted[inserted].pt, &cx, &cy);
      grid[static_cast<size_t>(cy) * cols + cx].push_back(static_cast<int>(inserted));
      ++inserted;
    }
    if (inserted == 0) continue;
    int cx = 0;
    int cy = 0;
    cell_of(sorted[i].pt, &cx, &cy);
    double best = std::numeric_limits<double>::infinity();
    const int max_ring = std::max(cols, rows);
    for (int ring = 0; ring <= max_ring; ++ring) {
      // Every point in ring r+1 or beyond is at least r * cell away.
      const double ring_min = (ring - 1) * cell;
      if (ring > 0 && ring_min > 0 && best <= ring_min * ring_min) break;
      for (int y = cy - ring; y <= cy + ring; ++y) {
        if (y < 0 || y >= rows) continue;
        const bool edge_row = (y == cy - ring || y == cy + ring);
        for (int x = cx - ring; x <= cx + ring; x += (edge_row ? 1 : 2 * ring)) {
          if (x >= 0 && x < cols) {
            for (int j : grid[static_cast<size_t>(y) * cols + x]) {
              const double dx = sorted[i].pt.x - sorted[static_cast<size_t>(j)].pt.x;
              const double dy = sorted[i].pt.y - sorted[static_cast<size_t>(j)].pt.y;
              best = std::min(best, dx * dx + dy * dy);
            }
          }
          if (ring == 0) break;
        }
      }
    }
    radius_sq[i] = best;
  }
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  // Largest radius first; equal radii keep the response order (stable).
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    return radius_sq[static_cast<size_t>(a)] > radius_sq[static_cast<size_t>(b)];
  });
  std::vector<char> keep(n, 0);
  for (size_t k = 0; k < n && k < static_cast<size_t>(max_features); ++k) {
    keep[static_cast<size_t>(order[k])] = 1;
  }
  return keep;
}

}  // namespace

const char* FeatureTypeName(FeatureType type) {
  switch (type) {
    case FeatureType::kSurf:
      return "surf";
    case FeatureType::kSift:
      return "sift";
    case FeatureType::kRootSift:
      return "rootsift";
    case FeatureType::kOrb:
      return "orb";
    case FeatureType::kAkaze:
      return "akaze";
  }
  return "unknown";
}

Expected<FeatureType> FeatureTypeFromName(const std::string& name) {
  for (FeatureType t : {FeatureType::kSurf, FeatureType::kSift, FeatureType::kRootSift,
                        FeatureType::kOrb, FeatureType::kAkaze}) {
    if (name == FeatureTypeName(t)) return t;
  }
  return Status::InvalidArgument("unknown feature type '" + name +
                                 "' (expected surf, sift, rootsift, orb or akaze)");
}

const char* DescriptorTypeName(DescriptorType type) {
  switch (type) {
    case DescriptorType::kFloat32:
      return "float32";
    case DescriptorType::kUint8:
      return "uint8";
    case DescriptorType::kBinary:
      return "binary";
  }
  return "unknown";
}

Expected<DescriptorType> DescriptorTypeFromName(const std::string& name) {
  for (DescriptorType t :
       {DescriptorType::kFloat32, DescriptorType::kUint8, DescriptorType::kBinary}) {
    if (name == DescriptorTypeName(t)) return t;
  }
  return Status::InvalidArgument("unknown descriptor type '" + name +
                                 "' (expected float32, uint8 or binary)");
}

const char* SpatialSelectionName(SpatialSelection selection) {
  switch (selection) {
    case SpatialSelection::kNone:
      return "none";
    case SpatialSelection::kGrid:
      return "grid";
    case SpatialSelection::kAnms:
      return "anms";
  }
  return "unknown";
}

Expected<SpatialSelection> SpatialSelectionFromName(const std::string& name) {
  for (SpatialSelection s :
       {SpatialSelection::kNone, SpatialSelection::kGrid, SpatialSelection::kAnms}) {
    if (name == SpatialSelectionName(s)) return s;
  }
  return Status::InvalidArgument("unknown spatial selection '" + name +
                                 "' (expected none, grid or anms)");
}

int DescriptorMatType(DescriptorType type) {
  return type == DescriptorType::kFloat32 ? CV_32F : CV_8U;
}

Status FeatureExtractor::Options::Check() const {
  if (type != FeatureType::kSurf && type != FeatureType::kSift && type != FeatureType::kRootSift &&
      type != FeatureType::kOrb && type != FeatureType::kAkaze) {
    return Status::InvalidArgument("FeatureExtractor::Options.type is not a known feature type");
  }
  if (equalization != Equalization::kNone && equalization != Equalization::kGlobalLuma &&
      equalization != Equalization::kClahe) {
    return Status::InvalidArgument("FeatureExtractor::Options.equalization is not known");
  }
  HELIMAP_RETURN_IF_ERROR(clahe.Check().WithContext("FeatureExtractor::Options.clahe"));
  HELIMAP_RETURN_IF_ERROR(surf.Check().WithContext("FeatureExtractor::Options.surf"));
  if (sift.num_octave_layers < 1 || sift.num_octave_layers > 10) {
    return OutOfRange("sift.num_octave_layers", "in 1..10", sift.num_octave_layers);
  }
  if (!(sift.contrast_threshold >= 0.0) || !std::isfinite(sift.contrast_threshold)) {
    return OutOfRange("sift.contrast_threshold", "finite and >= 0", sift.contrast_threshold);
  }
  if (!(sift.edge_threshold > 0.0) || !std::isfinite(sift.edge_threshold)) {
    return OutOfRange("sift.edge_threshold", "finite and > 0", sift.edge_threshold);
  }
  if (!(sift.sigma > 0.0) || !std::isfinite(sift.sigma)) {
    return OutOfRange("sift.sigma", "finite and > 0", sift.sigma);
  }
  if (orb.num_candidates < 1) return OutOfRange("orb.num_candidates", ">= 1", orb.num_candidates);
  if (!(orb.scale_factor > 1.0) || !std::isfinite(orb.scale_factor)) {
    return OutOfRange("orb.scale_factor", "finite and > 1", orb.scale_factor);
  }
  if (orb.num_levels < 1 || orb.num_levels > 32) {
    return OutOfRange("orb.num_levels", "in 1..32", orb.num_levels);
  }
  if (orb.edge_threshold < 0) return OutOfRange("orb.edge_threshold", ">= 0", orb.edge_threshold);
  if (orb.patch_size < 2) return OutOfRange("orb.patch_size", ">= 2", orb.patch_size);
  if (orb.fast_threshold < 1 || orb.fast_threshold > 255) {
    return OutOfRange("orb.fast_threshold", "in 1..255", orb.fast_threshold);
  }
  if (akaze.descriptor_channels < 1 || akaze.descriptor_channels > 3) {
    return OutOfRange("akaze.descriptor_channels", "1, 2 or 3", akaze.descriptor_channels);
  }
  const int akaze_full_bits = 162 * akaze.descriptor_channels;
  if (akaze.descriptor_size < 0 || akaze.descriptor_size > akaze_full_bits) {
    return OutOfRange("akaze.descriptor_size",
                      "in 0..162 * descriptor_channels (" + std::to_string(akaze_full_bits) + ")",
                      akaze.descriptor_size);
  }
  if (!(akaze.threshold > 0.0) || !std::isfinite(akaze.threshold)) {
    return OutOfRange("akaze.threshold", "finite and > 0", akaze.threshold);
  }
  if (akaze.num_octaves < 1 || akaze.num_octaves > 10) {
    return OutOfRange("akaze.num_octaves", "in 1..10", akaze.num_octaves);
  }
  if (akaze.num_octave_layers < 1 || akaze.num_octave_layers > 10) {
    return OutOfRange("akaze.num_octave_layers", "in 1..10", akaze.num_octave_layers);
  }
  if (akaze.diffusivity < 0 || akaze.diffusivity > 3) {
    return OutOfRange("akaze.diffusivity", "in 0..3", akaze.diffusivity);
  }
  if (max_features < 0) return OutOfRange("max_features", ">= 0", max_features);
  if (selection != SpatialSelection::kNone && selection != SpatialSelection::kGrid &&
      selection != SpatialSelection::kAnms) {
    return Status::InvalidArgument("FeatureExtractor::Options.selection is not known");
  }
  if (selection != SpatialSelection::kNone && max_features == 0) {
    return Status::InvalidArgument(
        "FeatureExtractor::Options.selection needs max_features > 0 (a budget to distribute)");
  }
  if (grid_cols < 1 || grid_cols > 1024) return OutOfRange("grid_cols", "in 1..1024", grid_cols);
  if (grid_rows < 1 || grid_rows > 1024) return OutOfRange("grid_rows", "in 1..1024", grid_rows);
  if (!(anms_robustness > 0.0 && anms_robustness <= 1.0)) {
    return OutOfRange("anms_robustness", "in (0, 1]", anms_robustness);
  }
  if (min_features < 0) return OutOfRange("min_features", ">= 0", min_features);
  if (!(adaptive_threshold_factor > 0.0 && adaptive_threshold_factor < 1.0)) {
    return OutOfRange("adaptive_threshold_factor", "in (0, 1)", adaptive_threshold_factor);
  }
  if (!(adaptive_min_threshold_ratio > 0.0 && adaptive_min_threshold_ratio <= 1.0)) {
    return OutOfRange("adaptive_min_threshold_ratio", "in (0, 1]", adaptive_min_threshold_ratio);
  }
  if (upsample_below_px < 0) return OutOfRange("upsample_below_px", ">= 0", upsample_below_px);
  return Status::Ok();
}

double DetectionThresholdOf(const FeatureExtractor::Options& options) {
  switch (options.type) {
    case FeatureType::kSurf:
      return options.surf.hessian_threshold;
    case FeatureType::kSift:
    case FeatureType::kRootSift:
      return options.sift.contrast_threshold;
    case FeatureType::kOrb:
      return options.orb.fast_threshold;
    case FeatureType::kAkaze:
      return options.akaze.threshold;
  }
  return 0.0;
}

DescriptorInfo DescriptorInfoFor(const FeatureExtractor::Options& options) {
  DescriptorInfo info;
  switch (options.type) {
    case FeatureType::kSurf:
      info.type = DescriptorType::kFloat32;
      info.dim = options.surf.extended ? 128 : 64;
      break;
    case FeatureType::kSift:
      info.type =
          options.sift.uint8_descriptors ? DescriptorType::kUint8 : DescriptorType::kFloat32;
      info.dim = 128;
      break;
    case FeatureType::kRootSift:
      info.type = DescriptorType::kFloat32;
      info.dim = 128;
      break;
    case FeatureType::kOrb:
      info.type = DescriptorType::kBinary;
      info.dim = 256;
      break;
    case FeatureType::kAkaze:
      info.type = DescriptorType::kBinary;
      // OpenCV packs the MLDB bits into ceil(bits / 8) bytes (zero padding); dim counts all
      // stored bits so that it is a multiple of 8, as the package format requires.
      {
        const int bits = options.akaze.descriptor_size > 0
                             ? options.akaze.descriptor_size
                             : 162 * options.akaze.descriptor_channels;
        info.dim = 8 * ((bits + 7) / 8);
      }
      break;
  }
  switch (info.type) {
    case DescriptorType::kFloat32:
      info.mat_cols = info.dim;
      info.bytes_per_row = 4 * info.dim;
      break;
    case DescriptorType::kUint8:
      info.mat_cols = info.dim;
      info.bytes_per_row = info.dim;
      break;
    case DescriptorType::kBinary:
      info.mat_cols = (info.dim + 7) / 8;
      info.bytes_per_row = info.mat_cols;
      break;
  }
  return info;
}

Status SortAndSelectFeatures(const cv::Size& image_size, int max_features,
                             SpatialSelection selection, int grid_cols, int grid_rows,
                             double anms_robustness, ImageFeatures* features) {
  const size_t n = features->keypoints.size();
  if (!features->descriptors.empty() && static_cast<size_t>(features->descriptors.rows) != n) {
    return Status::InvalidArgument("SortAndSelectFeatures: " + std::to_string(n) +
                                   " keypoints but " + std::to_string(features->descriptors.rows) +
                                   " descriptor rows");
  }
  if (max_features < 0 || grid_cols < 1 || grid_rows < 1 ||
      !(anms_robustness > 0.0 && anms_robustness <= 1.0)) {
    return Status::InvalidArgument("SortAndSelectFeatures: parameters out of range");
  }
  // Non-finite responses or positions cannot be ordered; they are dropped first.
  std::vector<int> order;
  order.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    const cv::KeyPoint& k = features->keypoints[i];
    if (std::isfinite(k.response) && std::isfinite(k.pt.x) && std::isfinite(k.pt.y) &&
        std::isfinite(k.size) && std::isfinite(k.angle)) {
      order.push_back(static_cast<int>(i));
    }
  }
  std::sort(order.begin(), order.end(), FeatureOrder{&features->keypoints, &features->descriptors});
  std::vector<cv::KeyPoint> sorted;
  sorted.reserve(order.size());
  for (int i : order) sorted.push_back(features->keypoints[static_cast<size_t>(i)]);

  std::vector<char> keep(sorted.size(), 1);
  if (max_features > 0 && sorted.size() > static_cast<size_t>(max_features)) {
    switch (selection) {
      case SpatialSelection::kNone:
        std::fill(keep.begin() + max_features, keep.end(), 0);
        break;
      case SpatialSelection::kGrid:
        keep = SelectGrid(sorted, image_size, max_features, grid_cols, grid_rows);
        break;
      case SpatialSelection::kAnms:
        keep = SelectAnms(sorted, image_size, max_features, anms_robustness);
        break;
    }
  }
  std::vector<cv::KeyPoint> kept_keypoints;
  std::vector<int> kept_rows;
  for (size_t i = 0; i < sorted.size(); ++i) {
    if (!keep[i]) continue;
    kept_keypoints.push_back(sorted[i]);
    kept_rows.push_back(order[i]);
  }
  if (!features->descriptors.empty() || features->descriptors.cols > 0) {
    cv::Mat descriptors(static_cast<int>(kept_rows.size()), features->descriptors.cols,
                        features->descriptors.type());
    for (size_t r = 0; r < kept_rows.size(); ++r) {
      features->descriptors.row(kept_rows[r]).copyTo(descriptors.row(static_cast<int>(r)));
    }
    features->descriptors = descriptors;
  }
  features->keypoints = std::move(kept_keypoints);
  return Status::Ok();
}

FeatureExtractor::FeatureExtractor(const Options& options) : options_(options) {
  assert(options_.Check().ok());
}

DescriptorInfo FeatureExtractor::descriptor_info() const { return DescriptorInfoFor(options_); }

Expected<ImageFeatures> FeatureExtractor::Extract(const cv::Mat& image) const {
  HELIMAP_RETURN_IF_ERROR(options_.Check());
  HELIMAP_ASSIGN_OR_RETURN(cv::Mat gray,
                           PreprocessToGray8(image, options_.equalization, options_.clahe));
  // Lowe's doubling (IJCV 2004, 3.3) for small images. INTER_LINEAR_EXACT is bit-exact on every
  // platform and SIMD path, which the rover's reproduction of the map's features relies on.
  const bool upsample =
      options_.upsample_below_px > 0 && std::max(gray.cols, gray.rows) < options_.upsample_below_px;
  cv::Mat detect_image = gray;
  if (upsample) {
    try {
      cv::resize(gray, detect_image, cv::Size(2 * gray.cols, 2 * gray.rows), 0, 0,
                 cv::INTER_LINEAR_EXACT);
    } catch (const cv::Exception& e) {
      return Status::Internal(std::string("upsampling before detection failed: ") + e.what());
    }
  }
  // Threshold passes: the configured threshold first, then lower ones while too few points are
  // found. Each pass is a full detection, so the result is exactly what a single detection at the
  // final threshold gives (and the rover, with the same options, ends on the same pass).
  Options pass_options = options_;
  const double configured = DetectionThresholdOf(options_);
  const double floor = configured * options_.adaptive_min_threshold_ratio;
  double threshold = configured;
  ImageFeatures features;
  for (int pass = 1;; ++pass) {
    ImageFeatures detected;
    detected.info = descriptor_info();
    switch (options_.type) {
      case FeatureType::kSurf:
        pass_options.surf.hessian_threshold = threshold;
        HELIMAP_RETURN_IF_ERROR(internal::DetectSurf(detect_image, pass_options.surf, &detected));
        break;
      case FeatureType::kSift:
      case FeatureType::kRootSift:
        pass_options.sift.contrast_threshold = threshold;
        HELIMAP_RETURN_IF_ERROR(internal::DetectSift(
            detect_image, pass_options.sift, options_.type == FeatureType::kRootSift, &detected));
        break;
      case FeatureType::kOrb:
        pass_options.orb.fast_threshold = static_cast<int>(threshold);
        HELIMAP_RETURN_IF_ERROR(internal::DetectOrb(detect_image, pass_options.orb, &detected));
        break;
      case FeatureType::kAkaze:
        pass_options.akaze.threshold = threshold;
        HELIMAP_RETURN_IF_ERROR(internal::DetectAkaze(detect_image, pass_options.akaze, &detected));
        break;
    }
    features = std::move(detected);
    features.detection_threshold = threshold;
    features.detection_passes = pass;
    const bool enough = static_cast<int>(features.keypoints.size()) >= options_.min_features;
    if (options_.min_features == 0 || enough || threshold <= floor) break;
    double next = std::max(floor, threshold * options_.adaptive_threshold_factor);
    if (options_.type == FeatureType::kOrb) {
      // FAST thresholds are whole grey levels, at least 1; a pass that would not change the
      // integer threshold is the floor.
      next = std::max(1.0, std::floor(next));
      if (next >= threshold) break;
    }
    threshold = next;
  }
  features.detection_scale = upsample ? 2.0 : 1.0;
  if (upsample) {
    // Back to input pixels. cv::resize maps output pixel centre u to input (u + 0.5) / 2 - 0.5
    // (OpenCV's convention: the top-left pixel centre at 0); sizes are diameters, halved.
    for (cv::KeyPoint& k : features.keypoints) {
      k.pt.x = (k.pt.x + 0.5f) * 0.5f - 0.5f;
      k.pt.y = (k.pt.y + 0.5f) * 0.5f - 0.5f;
      k.size *= 0.5f;
    }
  }
  const int expected_type = DescriptorMatType(features.info.type);
  if (features.keypoints.empty()) {
    features.descriptors = cv::Mat(0, features.info.mat_cols, expected_type);
  }
  if (features.descriptors.rows != static_cast<int>(features.keypoints.size()) ||
      features.descriptors.cols != features.info.mat_cols ||
      features.descriptors.type() != expected_type) {
    return Status::Internal(std::string(FeatureTypeName(options_.type)) + " produced " +
                            std::to_string(features.descriptors.rows) + "x" +
                            std::to_string(features.descriptors.cols) + " descriptors of type " +
                            std::to_string(features.descriptors.type()) + " for " +
                            std::to_string(features.keypoints.size()) + " keypoints, expected " +
                            std::to_string(features.info.mat_cols) + " columns of type " +
                            std::to_string(expected_type));
  }
  HELIMAP_RETURN_IF_ERROR(SortAndSelectFeatures(
      gray.size(), options_.max_features, options_.selection, options_.grid_cols,
      options_.grid_rows, options_.anms_robustness, &features));
  return features;
}

}  // namespace helimap::features
