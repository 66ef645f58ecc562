// The map builder's stages (internal to the pipeline; see mapbuilder/pipeline.h for the picture).
//
// BuildMap() (pipeline.cc) is a short driver that calls the stages below top to bottom, one file
// each:
//   stage_input.cc     RunInputStage      images.json-like InputSet (stills or video keyframes)
//   stage_features.cc  RunFeaturesStage   features/NNNNNN.hfeat + database.db
//   stage_matching.cc  RunMatchingStage   database.db matches + two_view_geometries
//   stage_mapper.cc    RunMapperStage     sparse/N;  RunCompleteStage: merge + rescue (complete/)
//   stage_georef.cc    RunGeorefStage     model_georef/ (and the ENU frame, MakeGeoFrame)
//   stage_package.cc   RunPackageStage    the .hmap package (always rebuilt)
//   stage_report.cc    RunReportStage     report.json + report.png (always rebuilt)
//
// Cache keys: a cached stage's key is StageKey(previous stage's key, name, <Stage>KeyJson(options))
// (stage_cache.h), where <Stage>KeyJson serializes exactly the options the stage reads. Options
// that only decide how fast a stage runs, not what it produces (num_threads), and options of the
// always-rebuilt package and report stages (dataset_name, min_registered, out_package) are in no
// key. Each stage with a key returns its marker's figures on a resumed run.
#pragma once

#include <Eigen/Core>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "base/status.h"
#include "colmap_io/model.h"
#include "features/feature_extractor.h"
#include "mapbuilder/geo_registration.h"
#include "mapbuilder/model_completion.h"
#include "mapbuilder/pair_matching.h"
#include "mapbuilder/pipeline.h"
#include "mapbuilder/stage_cache.h"

namespace helimap {
namespace mapbuilder {

// What every stage shares.
struct StageContext {
  std::string work;     // Work folder (stage outputs).
  std::string db_path;  // work/database.db.
  StageState state;     // Markers of completed stages.
};

// The cache key of every cached stage, each chained on the previous one.
struct StageKeys {
  std::string input, features, matching, mapper, complete, georef;
};

// The keys of `options` (reads the input folder's listing or the video's size and time).
StageKeys ComputeStageKeys(const BuildOptions& options);

// ------------------------------------------------------------------------------- input

// The input stage's output: what every later stage reads.
struct InputSet {
  std::string image_root;  // Folder the image names are relative to (work/keyframes for a video).
  bool is_video = false;
  bool intrinsics_given = false;  // From a cameras.json (else EXIF priors).
  std::vector<CameraIntrinsics> cameras;
  struct Item {
    std::string name, path;
    int camera = 0;  // Index into cameras.
    std::optional<double> time_s;
    std::optional<GpsFix> gps;
  };
  std::vector<Item> images;
  std::vector<SkippedImage> skipped;
  int num_offered = 0;  // Images or keyframes offered (used + skipped).
};

// Round trip of an InputSet through the input stage's marker.
nlohmann::json InputToJson(const InputSet& input);
InputSet InputFromJson(const nlohmann::json& j);

// The input options (paths, camera model, scan, keyframes, use_gps) and the input's files: name,
// size and modification time of every entry of images_dir, or the video's size and time.
nlohmann::json InputKeyJson(const BuildOptions& options);

// Lists the images or selects the video's keyframes; GPS; intrinsics priors. Resumed from
// stage_input.json when `key` matches.
Expected<InputSet> RunInputStage(const BuildOptions& options, const std::string& key,
                                 StageContext* context);

// ------------------------------------------------------------------------------- features

struct FeaturesOutput {
  std::vector<int> used;              // Indices into InputSet::images with features, in order.
  std::vector<int> num_features;      // Per input image; 0 for skipped ones.
  std::vector<SkippedImage> skipped;  // Images whose extraction failed.
};

// Every extractor option, from the serialization the package stores (features::ToFeatureConfig),
// and min_images.
nlohmann::json FeaturesKeyJson(const BuildOptions& options);

// work/features/NNNNNN.hfeat of input image `index`.
std::string FeatureFilePath(const std::string& work, size_t index);

// Descriptor row as floats (binary rows unpacked to 0/1): for retrieval and medoids.
std::vector<float> RowAsFloats(const cv::Mat& d, int row, features::DescriptorType type);

// Extracts the features of every input image and writes a fresh database (cameras, images with
// GPS priors, keypoints, quantized descriptors). FailedPrecondition below min_images.
Expected<FeaturesOutput> RunFeaturesStage(const BuildOptions& options, const InputSet& input,
                                          const std::string& key, StageContext* context);

// ------------------------------------------------------------------------------- geo frame

// The ENU frame of pairs, completion and geo-registration, and the images' GPS in it.
struct GeoFrame {
  std::optional<geo::EnuConverter> enu;                 // None without any GPS (and no enu_origin).
  std::vector<std::optional<Eigen::Vector3d>> gps_enu;  // Per input image, metres.

  // GPS in ENU of database image `id` (1-based index into `used`).
  std::optional<Eigen::Vector3d> OfImageId(uint32_t id, const std::vector<int>& used) const;
};

// Origin: options.enu_origin, else the first used image with GPS.
Expected<GeoFrame> MakeGeoFrame(const BuildOptions& options, const InputSet& input,
                                const FeaturesOutput& features);

// The geo-frame options (ellipsoid, enu_origin) as they enter the keys of the stages that use GPS.
nlohmann::json GeoFrameKeyJson(const BuildOptions& options);

// Every field of Sim3RobustOptions.
nlohmann::json Sim3OptionsJson(const geo::Sim3RobustOptions& options);

// ------------------------------------------------------------------------------- matching

struct MatchingOutput {
  long long num_pairs = 0;  // Selected.
  long long num_verified_pairs = 0;
  std::string strategy;  // PairStrategyName of the strategy used.
};

// Every field of MatcherOptions, PairSelectionOptions and VerificationOptions, mutual_matches,
// and the geo frame (pairs by GPS distance).
nlohmann::json MatchingKeyJson(const BuildOptions& options);

// The matching options shared by the matching stage and the completion's rescue.
PairMatchingOptions MatchingOptionsOf(const BuildOptions& options);

// The features of every database image (index u = id - 1) and their cameras' calibration.
Expected<MatchingImages> LoadMatchingImages(const std::string& work, const InputSet& input,
                                            const std::vector<int>& used, int threads);

// Selects pairs, matches and verifies them, and writes the database's matches.
// FailedPrecondition when no pair verifies.
Expected<MatchingOutput> RunMatchingStage(const BuildOptions& options, const InputSet& input,
                                          const FeaturesOutput& features, const GeoFrame& frame,
                                          const std::string& key, StageContext* context);

// ------------------------------------------------------------------------------- mapper

struct MapperOutput {
  std::vector<MapperModel> models;  // Largest first.
  MapperOptions mapper;             // As run (refinement of intrinsics decided).
};

// Every field of MapperOptions (incl. extra_args) and refine_intrinsics.
nlohmann::json MapperKeyJson(const BuildOptions& options);

// Runs `colmap mapper` into work/sparse.
Expected<MapperOutput> RunMapperStage(const BuildOptions& options, const InputSet& input,
                                      const FeaturesOutput& features, const std::string& key,
                                      StageContext* context);

// Every field of CompletionOptions, the georef options it places models with (Sim3RobustOptions,
// min_gps_images) and the geo frame.
nlohmann::json CompleteKeyJson(const BuildOptions& options);

// The completion's figures (report.json "completion" and the complete stage's marker).
nlohmann::json CompletionToJson(const CompletionResult& c);

// Merges the mapper's models and rescues left-out images (CompleteModels, model_completion.h).
Expected<CompletionResult> RunCompleteStage(const BuildOptions& options, const InputSet& input,
                                            const FeaturesOutput& features, const GeoFrame& frame,
                                            const MapperOutput& mapper, const std::string& key,
                                            StageContext* context);

// ------------------------------------------------------------------------------- georef

struct GeorefOutput {
  std::string source_model_dir;  // The completed model it aligned.
  std::string model_dir;         // work/model_georef.
  nlohmann::json figures;        // The marker (method, rms_*, num_inliers, residuals_m, ...).
  std::string method;            // "gps-sim3", "gravity", "gravity+flying-height", ...
  bool geo_registered = false;   // method == "gps-sim3".
  double rms_inliers_m = 0.0;
  double rms_all_m = 0.0;
  double rms_horizontal_m = 0.0;
  double rms_vertical_m = 0.0;
  int num_inliers = 0;
  geo::Sim3 map_from_model;
};

// The geo frame, every field of Sim3RobustOptions, scale_hint and min_gps_images.
nlohmann::json GeorefKeyJson(const BuildOptions& options);

// GPS similarity (or gravity alignment and a scale hint) of the completed model -> model_georef.
Expected<GeorefOutput> RunGeorefStage(const BuildOptions& options, const FeaturesOutput& features,
                                      const GeoFrame& frame, const std::string& model_dir,
                                      const std::string& key, StageContext* context);

// ------------------------------------------------------------------------------- package

struct PackageOutput {
  colmap::Reconstruction model;  // The geo-registered model the package holds.
  std::string dataset_name;
  std::string package_path;  // out_package, or IncompletePackagePath() of it.
  int num_registered = 0;
  long long num_landmarks = 0;
  double mean_reprojection_error_px = 0.0;
  double mean_track_length = 0.0;
  std::map<int, long long> track_length_histogram;  // Length -> landmarks (>= 10 folded in 10).
  bool complete = true;  // At least min_registered of the offered images are in the map.
  std::string failure;   // Why not, when !complete.
};

// Landmarks with tracks and medoid descriptors -> the featuredb package, written atomically.
Expected<PackageOutput> RunPackageStage(const BuildOptions& options, const InputSet& input,
                                        const FeaturesOutput& features, const GeoFrame& frame,
                                        const GeorefOutput& georef, StageContext* context);

// ------------------------------------------------------------------------------- report

// Per-image outcomes into report->images, then report.png and report.json.
Status RunReportStage(const BuildOptions& options, const InputSet& input,
                      const FeaturesOutput& features, const GeoFrame& frame,
                      const GeorefOutput& georef, const PackageOutput& package,
                      StageContext* context, BuildReport* report);

}  // namespace mapbuilder
}  // namespace helimap
