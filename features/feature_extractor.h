// Feature extraction shared bit for bit by the map builder and the rover.
//
// The map builder detects and describes features on aerial images and stores them, together with
// the FeatureExtractor::Options that produced them, in the map package (see feature_config.h). The
// rover rebuilds the same Options from the package and computes its features with the same code,
// so that rover and map descriptors are comparable. Everything here is deterministic: the same
// image and the same Options give byte-identical keypoints and descriptors on every run and for
// any number of threads (OpenCV's internal parallelism may reorder intermediate results; the final
// output is sorted by a total order, see Extract()).
//
// Pipeline of Extract():
//   1. contrast equalization (image_preprocessing.h): none, global luma (the flight-video paper's
//      YCrCb step) or CLAHE, at the input's bit depth;
//   2. conversion to 8-bit grey (ToGray8);
//   3. optionally, for small images (`upsample_below_px`), a 2x bilinear enlargement, as Lowe's
//      SIFT does before its first octave (IJCV 2004, section 3.3: doubling the image gives about
//      four times as many stable keypoints, because the finest scale the detector sees is then
//      half an input pixel); keypoints are mapped back to input pixels afterwards;
//   4. detection and description: the in-house SURF (surf.h; the papers' detector), OpenCV SIFT,
//      RootSIFT (Arandjelovic & Zisserman, CVPR 2012: L1-normalize, then square root, so that the
//      Euclidean distance compares like the Hellinger kernel), ORB or AKAZE (binary MLDB). With
//      `min_features` > 0, an image that gives fewer points at the configured detector threshold
//      is detected again at a lower threshold (times `adaptive_threshold_factor` per pass, down
//      to `adaptive_min_threshold_ratio` times the configured one) until it gives enough; the
//      passes depend only on the pixels and the options, so the rover repeats them exactly;
//   5. sorting by decreasing response with deterministic tie-breaking, then keeping the strongest
//      `max_features`, optionally with a spatially even selection: a grid that gives every cell its
//      share of the budget, or adaptive non-maximal suppression (ANMS, Brown, Szeliski & Winder,
//      CVPR 2005, section 3: keep the points whose distance to the nearest clearly stronger point
//      is largest), so that feature-poor areas keep some points.
//
// Descriptors are stored with their natural element type: float32 (SURF, SIFT, RootSIFT), uint8
// (SIFT with `sift.uint8_descriptors`, OpenCV's saturate_cast of the float values) or binary
// (ORB, AKAZE: packed bits, compared with the Hamming distance).
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "features/image_preprocessing.h"
#include "features/surf.h"

namespace helimap::features {

// Detector/descriptor family.
enum class FeatureType { kSurf, kSift, kRootSift, kOrb, kAkaze };

// Element type of a descriptor row. Float32 and uint8 descriptors are compared with the Euclidean
// (L2) distance, binary ones with the Hamming distance over their packed bits.
enum class DescriptorType { kFloat32, kUint8, kBinary };

// Which points survive when more than `max_features` are detected.
enum class SpatialSelection {
  kNone,  // The strongest `max_features` by response.
  kGrid,  // Each grid cell first keeps its strongest share; the remaining budget goes by response.
  kAnms,  // Adaptive non-maximal suppression (largest suppression radius first).
};

// Returns "surf", "sift", "rootsift", "orb" or "akaze".
const char* FeatureTypeName(FeatureType type);
// Parses a name written by FeatureTypeName(); InvalidArgument for anything else.
Expected<FeatureType> FeatureTypeFromName(const std::string& name);
// Returns "float32", "uint8" or "binary".
const char* DescriptorTypeName(DescriptorType type);
// Parses a name written by DescriptorTypeName(); InvalidArgument for anything else.
Expected<DescriptorType> DescriptorTypeFromName(const std::string& name);
// Returns "none", "grid" or "anms".
const char* SpatialSelectionName(SpatialSelection selection);
// Parses a name written by SpatialSelectionName(); InvalidArgument for anything else.
Expected<SpatialSelection> SpatialSelectionFromName(const std::string& name);

// The OpenCV matrix type of one descriptor row for `type`: CV_32F for kFloat32, CV_8U otherwise.
int DescriptorMatType(DescriptorType type);

// Shape of the descriptors an extractor produces.
struct DescriptorInfo {
  DescriptorType type = DescriptorType::kFloat32;  // Element type.
  // Elements per descriptor: floats for kFloat32, bytes for kUint8, bits for kBinary (always a
  // multiple of 8: all stored bits, including the zero padding of AKAZE descriptor lengths).
  int dim = 0;
  // Bytes per descriptor row (dim * 4, dim, or ceil(dim / 8)).
  int bytes_per_row = 0;
  // Columns of the descriptor cv::Mat (dim for kFloat32/kUint8, bytes for kBinary).
  int mat_cols = 0;
};

// Keypoints and descriptors of one image.
struct ImageFeatures {
  // Keypoints in OpenCV's pixel convention (centre of the top-left pixel at (0, 0)); add 0.5 when
  // writing to COLMAP or to a package (see colmap_convert.h). `size` is the diameter in pixels,
  // `angle` in degrees (-1 when not oriented), `response` the detector strength, `class_id` the
  // sign of the Laplacian for SURF (+1/-1), otherwise what the OpenCV detector sets (usually -1).
  std::vector<cv::KeyPoint> keypoints;
  // One row per keypoint, type DescriptorMatType(info.type), info.mat_cols columns.
  cv::Mat descriptors;
  // Element type and dimension of `descriptors`.
  DescriptorInfo info;
  // How the points were detected (figures, not inputs: they follow from the pixels and options).
  // The detector threshold of the pass whose points these are, in the family's own units
  // (surf.hessian_threshold, sift.contrast_threshold, orb.fast_threshold or akaze.threshold):
  // the configured one unless `min_features` lowered it.
  double detection_threshold = 0.0;
  int detection_passes = 0;      // Detector runs (1 + threshold reductions); 0 if not extracted.
  double detection_scale = 1.0;  // Enlargement of the detection image (2 when upsampled).
};

// Detects keypoints and computes descriptors with a configuration that is stored in the map
// package, so that the rover computes exactly what the map builder stored.
class FeatureExtractor {
 public:
  // Parameters of OpenCV's SIFT (cv::SIFT::create); used by kSift and kRootSift.
  struct SiftParams {
    int num_octave_layers = 3;         // Layers per octave (Lowe uses 3); 1..10.
    double contrast_threshold = 0.04;  // DoG contrast threshold (OpenCV units); >= 0.
    double edge_threshold = 10.0;      // Principal-curvature ratio limit; > 0.
    double sigma = 1.6;                // Gaussian sigma at octave 0, pixels; > 0.
    // kSift only: store descriptors as uint8 (OpenCV's rounding of the float values, 0..255).
    bool uint8_descriptors = false;
  };
  // Parameters of OpenCV's ORB (cv::ORB::create).
  struct OrbParams {
    int num_candidates = 10000;  // ORB's own nfeatures: points ranked before max_features; >= 1.
    double scale_factor = 1.2;   // Pyramid decimation ratio; > 1.
    int num_levels = 8;          // Pyramid levels; 1..32.
    int edge_threshold = 31;     // Border without features, pixels; >= 0.
    int patch_size = 31;         // Size of the oriented BRIEF patch, pixels; >= 2.
    int fast_threshold = 20;     // FAST intensity threshold, 8-bit grey levels; 1..255.
    bool harris_score = true;    // Rank by Harris score (true) or FAST score (false).
  };
  // Parameters of OpenCV's AKAZE (cv::AKAZE::create) with the binary MLDB descriptor.
  struct AkazeParams {
    bool upright = false;         // MLDB_UPRIGHT (no orientation) instead of MLDB.
    int descriptor_size = 0;      // Descriptor length in bits; 0 = full (162 * channels).
    int descriptor_channels = 3;  // 1, 2 or 3.
    double threshold = 0.001;     // Detector response threshold; > 0.
    int num_octaves = 4;          // Octaves of the nonlinear scale space; 1..10.
    int num_octave_layers = 4;    // Sub-levels per octave; 1..10.
    // Diffusivity: 0 = PM_G1, 1 = PM_G2, 2 = WEICKERT, 3 = CHARBONNIER (cv::KAZE values).
    int diffusivity = 1;
  };

  struct Options {
    FeatureType type = FeatureType::kSurf;                  // Detector/descriptor family.
    Equalization equalization = Equalization::kGlobalLuma;  // Contrast step before detection.
    ClaheParams clahe;                                      // Used when equalization == kClahe.
    SurfOptions surf;                                       // Used when type == kSurf.
    SiftParams sift;                                        // Used by kSift and kRootSift.
    OrbParams orb;                                          // Used when type == kOrb.
    AkazeParams akaze;                                      // Used when type == kAkaze.
    int max_features = 4000;  // Keep the strongest N after detection; 0 keeps all.
    SpatialSelection selection = SpatialSelection::kNone;  // How the N are chosen.
    int grid_cols = 8;  // kGrid: cells across the width; 1..1024.
    int grid_rows = 8;  // kGrid: cells across the height; 1..1024.
    // kAnms: a point suppresses a weaker one only if weaker.response < anms_robustness *
    // stronger.response (Brown et al.'s c_robust); (0, 1].
    double anms_robustness = 0.9;
    // Adaptive detection threshold: an image with fewer detected points than this (before the
    // max_features selection) is detected again at a lower threshold; 0 = off; >= 0.
    int min_features = 0;
    // Each further pass multiplies the detector threshold by this; (0, 1).
    double adaptive_threshold_factor = 0.5;
    // The lowest threshold tried, as a fraction of the configured one (the last pass uses exactly
    // this floor); (0, 1]. The default allows six halvings.
    double adaptive_min_threshold_ratio = 1.0 / 64.0;
    // Images whose longer side is shorter than this (pixels) are enlarged 2x (bilinear) before
    // detection; keypoint positions and sizes come back in input pixels; 0 = never; >= 0.
    int upsample_below_px = 0;

    // Returns InvalidArgument naming the first field out of range (e.g. "max_features").
    Status Check() const;
  };

  // Builds an extractor; the options must pass Check() (asserted in debug builds; Extract()
  // returns the Check() error otherwise).
  explicit FeatureExtractor(const Options& options);

  const Options& options() const { return options_; }

  // The element type and dimension of the descriptors this extractor produces.
  DescriptorInfo descriptor_info() const;

  // Equalizes `image` (8/16-bit, grey/BGR/BGRA), converts it to 8-bit grey, optionally enlarges
  // it, detects (with the adaptive threshold passes), describes and selects features. Keypoints
  // come sorted by decreasing response, ties broken by y, x, size, angle, octave, class_id and
  // finally the descriptor bytes, so that the output is a pure function of the pixels and the
  // options. Returns InvalidArgument for unsupported images or bad options, Internal if OpenCV
  // fails. Thread-safe: Extract() may be called concurrently on one extractor.
  Expected<ImageFeatures> Extract(const cv::Mat& image) const;

 private:
  Options options_;
};

// Returns the descriptor element type and dimension that `options` produce (no image needed).
DescriptorInfo DescriptorInfoFor(const FeatureExtractor::Options& options);

// The configured detector threshold of the active family of `options`, in that family's units
// (see ImageFeatures::detection_threshold).
double DetectionThresholdOf(const FeatureExtractor::Options& options);

// Reorders `features` by the total order described at FeatureExtractor::Extract() and keeps the
// `max_features` selected by `selection` in an image of `image_size` (pixels); max_features == 0
// keeps all. Exposed for tests and for callers that detect with other code. `features.descriptors`
// may be empty (then only keypoints are reordered). Returns InvalidArgument when the descriptor
// row count does not match the keypoint count or the parameters are out of range.
Status SortAndSelectFeatures(const cv::Size& image_size, int max_features,
                             SpatialSelection selection, int grid_cols, int grid_rows,
                             double anms_robustness, ImageFeatures* features);

}  // namespace helimap::features
