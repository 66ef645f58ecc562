#include "mapbuilder/pipeline.h"

#include "base/file_util.h"
#include "mapbuilder/stages.h"

namespace helimap {
namespace mapbuilder {

Status BuildOptions::Check() const {
  if (images_dir.empty() == video_path.empty()) {
    return Status::InvalidArgument("give exactly one of --images DIR and --video FILE");
  }
  if (out_package.empty()) return Status::InvalidArgument("--out PKG is required");
  if (CameraModelNumParams(camera_model) < 0) {
    return Status::InvalidArgument("camera_model: unknown COLMAP model '" + camera_model + "'");
  }
  if (min_images < 2) return Status::InvalidArgument("min_images must be >= 2");
  if (num_threads < 1) return Status::InvalidArgument("num_threads must be >= 1");
  if (min_gps_images < 3) return Status::InvalidArgument("min_gps_images must be >= 3");
  HELIMAP_RETURN_IF_ERROR(scan.Check());
  HELIMAP_RETURN_IF_ERROR(keyframes.Check());
  HELIMAP_RETURN_IF_ERROR(features.Check());
  HELIMAP_RETURN_IF_ERROR(matcher.Check());
  HELIMAP_RETURN_IF_ERROR(pairs.Check());
  HELIMAP_RETURN_IF_ERROR(verification.Check());
  HELIMAP_RETURN_IF_ERROR(mapper.Check());
  HELIMAP_RETURN_IF_ERROR(completion.Check());
  if (!(min_registered >= 0.0 && min_registered <= 1.0)) {
    return Status::InvalidArgument("min_registered (--min-registered) must be in [0, 1]");
  }
  HELIMAP_RETURN_IF_ERROR(ellipsoid.Check());
  HELIMAP_RETURN_IF_ERROR(georef.Check());
  if (scale_hint.kind != geo::MetricScaleHint::Kind::kNone && !(scale_hint.value_m > 0.0)) {
    return Status::InvalidArgument("metric scale hint must be positive");
  }
  return Status::Ok();
}

BuildOptions DefaultBuildOptions() {
  BuildOptions o;
  o.features.type = features::FeatureType::kSurf;
  o.features.equalization = features::Equalization::kGlobalLuma;
  o.features.surf.hessian_threshold = 1000.0;
  o.features.max_features = 6000;
  o.features.selection = features::SpatialSelection::kGrid;
  // Images with few blobs at the threshold (low contrast, small video frames) are re-detected at a
  // lower one (features/feature_extractor.h), and frames under 400 px are enlarged 2x before
  // detection (the simulator's 256x192 video: 3.5 -> 2.1 cm; stills 5.1 -> 4.2 mm;
  // docs/mapbuilder.md).
  o.features.min_features = 1500;
  o.features.upsample_below_px = 400;
  o.matcher.algorithm = features::MatchAlgorithm::kFlannKdTree;
  o.matcher.ratio_test = true;
  o.matcher.ratio = 0.8;
  o.matcher.cross_check = false;  // Done here with both images' indices (mutual_matches).
  o.matcher.checks = 64;
  o.georef.inlier_threshold_m = 10.0;
  o.georef.huber_scale_m = 3.0;
  o.georef.vertical_weight = 0.2;  // Consumer GPS altitude is far noisier than lat/lon.
  return o;
}

StageKeys ComputeStageKeys(const BuildOptions& options) {
  StageKeys k;
  k.input = StageKey("", "input", InputKeyJson(options));
  k.features = StageKey(k.input, "features", FeaturesKeyJson(options));
  k.matching = StageKey(k.features, "matching", MatchingKeyJson(options));
  k.mapper = StageKey(k.matching, "mapper", MapperKeyJson(options));
  k.complete = StageKey(k.mapper, "complete", CompleteKeyJson(options));
  k.georef = StageKey(k.complete, "georef", GeorefKeyJson(options));
  return k;
}

// The driver: every stage in order (mapbuilder/stages.h), each figure copied into the report as
// soon as its stage returns. A stage that fails stops the build with its error.
Expected<BuildReport> BuildMap(const BuildOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  BuildReport report;
  StageContext ctx;
  ctx.work = options.work_dir.empty() ? options.out_package + ".work" : options.work_dir;
  ctx.db_path = ctx.work + "/database.db";
  ctx.state = StageState{ctx.work, options.force, &report.timings};
  report.work_dir = ctx.work;
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(ctx.work));
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(ctx.work + "/features"));
  const StageKeys keys = ComputeStageKeys(options);

  HELIMAP_ASSIGN_OR_RETURN(const InputSet input, RunInputStage(options, keys.input, &ctx));
  report.num_input_images = input.num_offered;
  report.skipped = input.skipped;

  HELIMAP_ASSIGN_OR_RETURN(const FeaturesOutput features,
                           RunFeaturesStage(options, input, keys.features, &ctx));
  report.skipped.insert(report.skipped.end(), features.skipped.begin(), features.skipped.end());
  report.num_used_images = static_cast<int>(features.used.size());
  HELIMAP_ASSIGN_OR_RETURN(const GeoFrame frame, MakeGeoFrame(options, input, features));

  HELIMAP_ASSIGN_OR_RETURN(const MatchingOutput matching,
                           RunMatchingStage(options, input, features, frame, keys.matching, &ctx));
  report.num_pairs = matching.num_pairs;
  report.num_verified_pairs = matching.num_verified_pairs;
  report.pair_strategy = matching.strategy;

  HELIMAP_ASSIGN_OR_RETURN(const MapperOutput mapper,
                           RunMapperStage(options, input, features, keys.mapper, &ctx));
  report.num_models = static_cast<int>(mapper.models.size());
  for (const auto& m : mapper.models) report.model_sizes.push_back(m.num_images);

  HELIMAP_ASSIGN_OR_RETURN(report.completion, RunCompleteStage(options, input, features, frame,
                                                               mapper, keys.complete, &ctx));

  HELIMAP_ASSIGN_OR_RETURN(
      const GeorefOutput georef,
      RunGeorefStage(options, features, frame, report.completion.model_dir, keys.georef, &ctx));
  report.georef_method = georef.method;
  report.geo_registered = georef.geo_registered;
  report.gps_rms_m = georef.rms_inliers_m;
  report.gps_rms_all_m = georef.rms_all_m;
  report.gps_rms_horizontal_m = georef.rms_horizontal_m;
  report.gps_rms_vertical_m = georef.rms_vertical_m;
  report.gps_inliers = georef.num_inliers;
  report.map_from_model = georef.map_from_model;

  HELIMAP_ASSIGN_OR_RETURN(const PackageOutput package,
                           RunPackageStage(options, input, features, frame, georef, &ctx));
  report.track_length_histogram = package.track_length_histogram;
  report.num_registered = package.num_registered;
  report.num_landmarks = package.num_landmarks;
  report.mean_reprojection_error_px = package.mean_reprojection_error_px;
  report.mean_track_length = package.mean_track_length;
  report.complete = package.complete;
  report.failure = package.failure;
  report.package_path = package.package_path;

  HELIMAP_RETURN_IF_ERROR(
      RunReportStage(options, input, features, frame, georef, package, &ctx, &report));
  return report;
}

}  // namespace mapbuilder
}  // namespace helimap
