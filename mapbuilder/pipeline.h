// The map builder pipeline: aerial stills or a video -> COLMAP SfM -> geo-registered CGM package.
//
// Stages (one file each, mapbuilder/stage_*.cc, declared in mapbuilder/stages.h), each writing its
// output into the work folder and then a marker `stage_<name>.json` holding its key: a hash of the
// previous stage's key and of the serialized options it reads (for input also the input files'
// names, sizes and modification times):
//   input     list the stills (or select video keyframes), EXIF / telemetry GPS, intrinsics priors
//             -> images.json (and keyframes/ for a video)
//   features  the shared extractor (default SURF on globally equalized luma, as the papers) ->
//             features/NNNNNN.hfeat (our keypoints + descriptors) and database.db (cameras,
//             images, keypoints, quantized descriptors)
//   matching  pair selection, the shared matcher (FLANN kd-tree, ratio test, mutual check),
//             OpenCV RANSAC verification -> database.db matches + two_view_geometries
//   mapper    `colmap mapper` with nadir-survey options -> sparse/N (largest model first)
//   complete  merge of the mapper's models and rescue of left-out images -> complete/
//   georef    GPS -> ENU (GeographicLib), RANSAC + Ceres similarity, or gravity alignment and a
//             metric scale hint without GPS -> model_georef/ + georef.json
//   package   landmarks with tracks and representative descriptors -> the featuredb package
//   report    report.json + report.png (top view)
// Re-running with the same options resumes after the last completed stage; a changed option
// re-runs its stage and every later one. The package is written atomically, so an interrupted run
// never leaves half a package.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "base/status.h"
#include "features/feature_extractor.h"
#include "features/matcher.h"
#include "mapbuilder/colmap_runner.h"
#include "mapbuilder/geo_registration.h"
#include "mapbuilder/geometric_verification.h"
#include "mapbuilder/image_input.h"
#include "mapbuilder/model_completion.h"
#include "mapbuilder/pair_selection.h"
#include "mapbuilder/video_input.h"

namespace helimap {
namespace mapbuilder {

// Whether bundle adjustment refines the intrinsics.
enum class RefineIntrinsics {
  kAuto,  // Refine focal length and distortion for EXIF priors; keep a given cameras.json fixed.
  kYes,
  kNo,
};

struct BuildOptions {
  // --- input ---
  std::string images_dir;      // Folder of stills; exactly one of images_dir / video_path.
  std::string video_path;      // Video file (mp4 or anything OpenCV/ffmpeg decodes).
  std::string telemetry_path;  // GPS side file for a video (simulator CSV or DJI .SRT), or for
                               // stills a CSV `name,time_s,lat_deg,lon_deg,alt_m`; "" = auto
                               // (<video>.srt / .SRT, or ../gps.csv next to the image folder).
  std::string camera_json;     // Intrinsics file (cameras.json form); "" = auto (../cameras.json
                               // next to the image folder or video), else EXIF priors.
  std::string camera_model = "SIMPLE_RADIAL";  // Model for EXIF priors.
  RefineIntrinsics refine_intrinsics = RefineIntrinsics::kAuto;
  ImageScanOptions scan;      // Folder listing.
  KeyframeOptions keyframes;  // Video keyframe selection.
  int min_images = 3;         // Fewer usable images is an error.
  bool use_gps = true;        // Use GPS (EXIF / side file) for pairs and geo-registration.

  // --- outputs ---
  std::string out_package;   // The .hmap package to write.
  std::string work_dir;      // Stage outputs; "" = out_package + ".work".
  std::string dataset_name;  // Stored in the package metadata; "" = the input folder's name.

  // --- features and matching ---
  features::FeatureExtractor::Options features;  // Defaults set by DefaultBuildOptions().
  features::MatcherOptions matcher;
  bool mutual_matches = true;  // Keep only mutual nearest neighbours (both directions).
  PairSelectionOptions pairs;
  VerificationOptions verification;
  int num_threads = 2;  // Worker threads for extraction and matching.

  // --- SfM ---
  MapperOptions mapper;
  CompletionOptions completion;  // Merge of several models and rescue of left-out images.
  // Fewer registered images than this fraction of those offered fails the build (the package and
  // report are still written, as <out>.incomplete.hmap, for inspection); 0 = never fail.
  double min_registered = 0.9;

  // --- geo-registration ---
  geo::Ellipsoid ellipsoid;                 // Of the GPS tags.
  std::optional<geo::Geodetic> enu_origin;  // ENU origin; default: the first GPS fix.
  geo::Sim3RobustOptions georef;            // RANSAC + Ceres options.
  geo::MetricScaleHint scale_hint;          // Without GPS: metric scale from the user.
  int min_gps_images = 3;                   // Fewer registered images with GPS: no geo-reference.

  bool force = false;  // Ignore completed stages and run everything again.

  Status Check() const;
};

// The defaults used by the CLI: SURF (hessian 1000, up to 6000 features) on globally equalized
// luma, FLANN kd-tree matching with the ratio test, nadir-survey mapper options.
BuildOptions DefaultBuildOptions();

// Wall time of one stage, and whether it ran in this invocation or was resumed.
struct StageTiming {
  std::string stage;
  double seconds = 0.0;
  bool resumed = false;
};

// Per-image outcome.
struct ImageOutcome {
  std::string name;
  bool registered = false;
  int num_features = 0;
  int num_observations = 0;  // Keypoints that became landmark observations.
  bool has_gps = false;
  double gps_residual_m = -1.0;  // |aligned centre - GPS| when geo-registered, else -1.
  int mapper_model = -1;         // Mapper model that held it (0 = largest), -1 = none.
  std::string reason;            // Why it is not in the map ("" when registered).
};

// What BuildMap() did: the figures of the report.
struct BuildReport {
  int num_input_images = 0;  // Images or keyframes offered.
  int num_used_images = 0;   // Decoded and written to the database.
  std::vector<SkippedImage> skipped;
  int num_registered = 0;
  int num_models = 0;                  // Models the mapper returned.
  std::vector<long long> model_sizes;  // Registered images of each mapper model, largest first.
  CompletionResult completion;         // Merge and rescue passes.
  long long num_landmarks = 0;
  double mean_reprojection_error_px = 0.0;
  double mean_track_length = 0.0;
  std::map<int, long long> track_length_histogram;  // Length -> landmarks (>= 10 folded in 10).
  long long num_pairs = 0;
  long long num_verified_pairs = 0;
  std::string pair_strategy;
  bool geo_registered = false;
  std::string georef_method;  // "gps-sim3", "gravity", "gravity+flying-height", ...
  double gps_rms_m = 0.0;     // RMS of GPS residuals over inliers.
  double gps_rms_all_m = 0.0;
  double gps_rms_horizontal_m = 0.0;  // Horizontal part over all GPS images.
  double gps_rms_vertical_m = 0.0;    // Vertical part over all GPS images.
  int gps_inliers = 0;
  geo::Sim3 map_from_model;  // The transform applied to the SfM model.
  std::vector<ImageOutcome> images;
  std::vector<StageTiming> timings;
  std::string package_path;
  std::string report_json_path;
  std::string report_png_path;
  std::string work_dir;
  // False when fewer than min_registered of the offered images are in the map: the package was
  // written as <out>.incomplete.hmap (package_path) and `failure` says why.
  bool complete = true;
  std::string failure;
};

// Where a build below BuildOptions::min_registered writes its package: "dir/map.hmap" ->
// "dir/map.incomplete.hmap".
std::string IncompletePackagePath(const std::string& out_package);

// Runs (or resumes) the whole pipeline. Errors name the stage, the file and the problem: no
// images, too few usable images, COLMAP missing or failing, no model.
Expected<BuildReport> BuildMap(const BuildOptions& options);

}  // namespace mapbuilder
}  // namespace helimap
