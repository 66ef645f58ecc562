#include <filesystem>
#include <nlohmann/json.hpp>

#include "base/file_util.h"
#include "base/logging.h"
#include "mapbuilder/stages.h"

namespace helimap {
namespace mapbuilder {
namespace fs = std::filesystem;
using nlohmann::json;

json MapperKeyJson(const BuildOptions& o) {
  const MapperOptions& m = o.mapper;
  json mapper = {{"colmap_executable", m.colmap_executable},
                 {"timeout_s", m.timeout_s},
                 {"num_threads", m.num_threads},
                 {"init_min_tri_angle_deg", m.init_min_tri_angle_deg},
                 {"init_min_num_inliers", m.init_min_num_inliers},
                 {"min_num_matches", m.min_num_matches},
                 {"abs_pose_min_num_inliers", m.abs_pose_min_num_inliers},
                 {"tri_min_angle_deg", m.tri_min_angle_deg},
                 {"refine_focal_length", m.refine_focal_length},
                 {"refine_principal_point", m.refine_principal_point},
                 {"refine_extra_params", m.refine_extra_params},
                 {"ba_global_images_ratio", m.ba_global_images_ratio},
                 {"ba_global_points_ratio", m.ba_global_points_ratio},
                 {"ba_global_max_num_iterations", m.ba_global_max_num_iterations},
                 {"ba_local_max_num_iterations", m.ba_local_max_num_iterations},
                 {"multiple_models", m.multiple_models},
                 {"extra_args", m.extra_args}};
  // The refinement actually run also depends on the input's intrinsics_given, which the input
  // stage's key (the chain) covers.
  return {{"mapper", mapper}, {"refine_intrinsics", static_cast<int>(o.refine_intrinsics)}};
}

json CompleteKeyJson(const BuildOptions& o) {
  const CompletionOptions& c = o.completion;
  json completion = {{"merge", c.merge},
                     {"rescue", c.rescue},
                     {"rescue_neighbors", c.rescue_neighbors},
                     {"rescue_exhaustive_max_images", c.rescue_exhaustive_max_images},
                     {"rescue_abs_pose_min_num_inliers", c.rescue_abs_pose_min_num_inliers},
                     {"rescue_min_num_inliers", c.rescue_min_num_inliers}};
  // Models are placed by GPS in the ENU frame with the georef options (CompletionInput).
  return {{"completion", completion},
          {"frame", GeoFrameKeyJson(o)},
          {"georef", Sim3OptionsJson(o.georef)},
          {"min_gps_images", o.min_gps_images}};
}

json CompletionToJson(const CompletionResult& c) {
  json j;
  j["merged"] = c.merged;
  j["registered_mapper"] = c.registered_mapper;
  j["registered_merged"] = c.registered_merged;
  j["registered_final"] = c.registered_final;
  j["rescue_ran"] = c.rescue_ran;
  j["rescue_pairs"] = c.rescue_pairs;
  j["rescue_verified"] = c.rescue_verified;
  j["rescue_failure"] = c.rescue_failure;
  json of = json::object();
  for (const auto& [id, m] : c.mapper_model_of) of[std::to_string(id)] = m;
  j["mapper_model_of"] = of;
  j["models"] = json::array();
  for (const auto& p : c.placements) {
    j["models"].push_back({{"model", p.model},
                           {"images", p.num_images},
                           {"gps_images", p.num_gps},
                           {"placed", p.placed},
                           {"placed_by", p.placed_by},
                           {"bridges", p.num_bridges},
                           {"gps_rms_m", p.gps_rms_m},
                           {"reason", p.reason}});
  }
  return j;
}

namespace {

CompletionResult CompletionFromJson(const json& j) {
  CompletionResult c;
  c.model_dir = j.at("model");
  c.merged = j.at("merged");
  c.registered_mapper = j.at("registered_mapper");
  c.registered_merged = j.at("registered_merged");
  c.registered_final = j.at("registered_final");
  c.rescue_ran = j.at("rescue_ran");
  c.rescue_pairs = j.at("rescue_pairs");
  c.rescue_verified = j.at("rescue_verified");
  c.rescue_failure = j.at("rescue_failure");
  for (const auto& [id, m] : j.at("mapper_model_of").items()) {
    c.mapper_model_of[static_cast<uint32_t>(std::stoul(id))] = m.get<int>();
  }
  for (const auto& m : j.at("models")) {
    ModelPlacement p;
    p.model = m.at("model");
    p.num_images = m.at("images");
    p.num_gps = m.at("gps_images");
    p.placed = m.at("placed");
    p.placed_by = m.at("placed_by");
    p.num_bridges = m.at("bridges");
    p.gps_rms_m = m.at("gps_rms_m");
    p.reason = m.at("reason");
    c.placements.push_back(p);
  }
  return c;
}

// The mapper options as run: bundle adjustment refines the intrinsics for EXIF priors (kAuto)
// and keeps a given cameras.json fixed.
MapperOptions EffectiveMapperOptions(const BuildOptions& options, const InputSet& input) {
  MapperOptions mapper = options.mapper;
  const bool refine =
      options.refine_intrinsics == RefineIntrinsics::kYes ||
      (options.refine_intrinsics == RefineIntrinsics::kAuto && !input.intrinsics_given);
  mapper.refine_focal_length = refine;
  mapper.refine_extra_params = refine;
  return mapper;
}

}  // namespace

Expected<MapperOutput> RunMapperStage(const BuildOptions& options, const InputSet& input,
                                      const FeaturesOutput& features, const std::string& key,
                                      StageContext* context) {
  MapperOutput out;
  out.mapper = EffectiveMapperOptions(options, input);
  const std::string& work = context->work;
  const std::string sparse = work + "/sparse";
  json j;
  if (context->state.Done("mapper", key, &j) && j.contains("models") &&
      PathExists(j.at("models").at(0).at("path").get<std::string>())) {
    for (const auto& m : j.at("models")) {
      out.models.push_back({m.at("path"), m.at("index"), m.at("num_images")});
    }
    HLOG(INFO) << "mapper: resumed (" << out.models.size() << " models)";
    return out;
  }
  const double t0 = Now();
  const std::string tmp = sparse + ".tmp";
  std::error_code ec;
  fs::remove_all(tmp, ec);
  fs::remove(work + "/colmap_mapper.log", ec);
  HELIMAP_ASSIGN_OR_RETURN(
      MapperResult mr,
      RunColmapMapper(context->db_path, input.image_root, tmp, work + "/colmap_mapper.log",
                      static_cast<int>(features.used.size()), out.mapper));
  fs::remove_all(sparse, ec);
  fs::rename(tmp, sparse, ec);
  if (ec) return Status::IoError(sparse + ": cannot rename mapper output (" + ec.message() + ")");
  json list = json::array();
  for (const auto& m : mr.models) {
    out.models.push_back({sparse + "/" + std::to_string(m.index), m.index, m.num_images});
    list.push_back(
        {{"path", out.models.back().path}, {"index", m.index}, {"num_images", m.num_images}});
  }
  if (mr.models.size() > 1) {
    HLOG(WARNING) << "mapper returned " << mr.models.size() << " models " << list.dump()
                  << "; merging and rescuing next";
  }
  HELIMAP_RETURN_IF_ERROR(context->state.Complete("mapper", key, Now() - t0, {{"models", list}}));
  return out;
}

Expected<CompletionResult> RunCompleteStage(const BuildOptions& options, const InputSet& input,
                                            const FeaturesOutput& features, const GeoFrame& frame,
                                            const MapperOutput& mapper, const std::string& key,
                                            StageContext* context) {
  json j;
  if (context->state.Done("complete", key, &j) && PathExists(j.value("model", ""))) {
    CompletionResult c = CompletionFromJson(j);
    HLOG(INFO) << "complete: resumed (" << c.model_dir << ")";
    return c;
  }
  const double t0 = Now();
  const std::vector<int>& used = features.used;
  CompletionInput ci;
  ci.database_path = context->db_path;
  ci.image_root = input.image_root;
  ci.work_dir = context->work;
  ci.models = mapper.models;
  ci.num_images = static_cast<int>(used.size());
  ci.gps_enu = [&](uint32_t id) { return frame.OfImageId(id, used); };
  ci.load_images = [&]() -> Expected<MatchingImages> {
    return LoadMatchingImages(context->work, input, used, options.num_threads);
  };
  ci.matching = MatchingOptionsOf(options);
  ci.mapper = mapper.mapper;
  ci.georef = options.georef;
  ci.min_gps_images = options.min_gps_images;
  HELIMAP_ASSIGN_OR_RETURN(CompletionResult c, CompleteModels(ci, options.completion));
  json cj = CompletionToJson(c);
  cj["model"] = c.model_dir;
  HELIMAP_RETURN_IF_ERROR(context->state.Complete("complete", key, Now() - t0, cj));
  return c;
}

}  // namespace mapbuilder
}  // namespace helimap
