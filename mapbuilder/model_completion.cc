#include "mapbuilder/model_completion.h"

#include <algorithm>
#include <filesystem>

#include "base/file_util.h"
#include "base/logging.h"

namespace helimap {
namespace mapbuilder {
namespace fs = std::filesystem;

Status CompletionOptions::Check() const {
  if (rescue_neighbors < 1) {
    return Status::InvalidArgument("CompletionOptions.rescue_neighbors must be >= 1");
  }
  if (rescue_exhaustive_max_images < 0) {
    return Status::InvalidArgument("CompletionOptions.rescue_exhaustive_max_images must be >= 0");
  }
  if (rescue_abs_pose_min_num_inliers < 6) {
    return Status::InvalidArgument(
        "CompletionOptions.rescue_abs_pose_min_num_inliers must be >= 6");
  }
  if (rescue_min_num_inliers < 8) {
    return Status::InvalidArgument("CompletionOptions.rescue_min_num_inliers must be >= 8");
  }
  return Status::Ok();
}

namespace {

// A fresh output folder (a previous attempt's leftovers removed).
Status FreshDir(const std::string& dir) {
  std::error_code ec;
  fs::remove_all(dir, ec);
  return CreateDirectories(dir);
}

// The model a COLMAP tool wrote into `dir` (directly, or as dir/N/ for the mapper's sub-models).
std::string ModelIn(const std::string& dir) {
  if (PathExists(dir + "/images.bin")) return dir;
  const auto sub = ListMapperModels(dir);
  return sub.empty() ? std::string() : sub.front().path;
}

// Merge pass: several models placed by GPS -> one bundle-adjusted model in out/merged.
Expected<std::string> MergePass(const CompletionInput& in,
                                const std::vector<colmap::Reconstruction>& models,
                                CompletionResult* result) {
  HELIMAP_ASSIGN_OR_RETURN(colmap::Database db, colmap::Database::Open(in.database_path));
  MergeOptions mo;
  mo.gps = in.georef;
  mo.min_gps_images = in.min_gps_images;
  HELIMAP_ASSIGN_OR_RETURN(MergedModels mm, MergeModels(models, in.gps_enu, &db, mo));
  result->placements = mm.placements;
  for (const auto& p : mm.placements) {
    HLOG(INFO) << "merge: model " << p.model << " (" << p.num_images << " images, " << p.num_gps
               << " with GPS): "
               << (p.placed ? "placed by " + p.placed_by +
                                  (p.placed_by == "bridges"
                                       ? " (" + std::to_string(p.num_bridges) + " landmarks)"
                                       : std::string())
                            : p.reason);
  }
  if (mm.num_placed < 2) return std::string();
  const std::string root = in.work_dir + "/complete";
  const std::string united = root + "/merge_united", tri = root + "/merge_triangulated",
                    adjusted = root + "/merged";
  HELIMAP_RETURN_IF_ERROR(FreshDir(united));
  HELIMAP_RETURN_IF_ERROR(colmap::WriteBinaryModel(mm.merged, united));
  // Matches between images of different models become shared landmarks (poses fixed).
  HELIMAP_RETURN_IF_ERROR(FreshDir(tri));
  std::vector<std::string> args = {
      "--database_path", in.database_path, "--image_path",  in.image_root,
      "--input_path",    united,           "--output_path", tri};
  // point_triangulator takes the --Mapper.* options except these two (flag, value pairs).
  const auto flags = MapperFlags(in.mapper);
  for (size_t i = 0; i + 1 < flags.size(); i += 2) {
    if (flags[i] == "--Mapper.multiple_models" || flags[i] == "--Mapper.num_threads") continue;
    args.push_back(flags[i]);
    args.push_back(flags[i + 1]);
  }
  HELIMAP_RETURN_IF_ERROR(
      RunColmapTool("point_triangulator", args, root + "/point_triangulator.log", in.mapper));
  HELIMAP_RETURN_IF_ERROR(FreshDir(adjusted));
  HELIMAP_RETURN_IF_ERROR(RunColmapTool(
      "bundle_adjuster",
      {"--input_path", tri, "--output_path", adjusted, "--BundleAdjustment.refine_focal_length",
       in.mapper.refine_focal_length ? "1" : "0", "--BundleAdjustment.refine_principal_point",
       in.mapper.refine_principal_point ? "1" : "0", "--BundleAdjustment.refine_extra_params",
       in.mapper.refine_extra_params ? "1" : "0"},
      root + "/bundle_adjuster.log", in.mapper));
  if (ModelIn(adjusted).empty()) {
    return Status::ExternalError("colmap bundle_adjuster wrote no model into " + adjusted);
  }
  result->merged = true;
  return adjusted;
}

// The rescue's new pairs: each left-out image with its nearest images by GPS, or with every image
// when there is no GPS and the survey is small; pairs matched before are not tried again.
std::vector<std::pair<int, int>> RescuePairs(const CompletionInput& in, const CompletionOptions& o,
                                             const std::set<uint32_t>& registered,
                                             const std::set<std::pair<int, int>>& tried) {
  std::set<std::pair<int, int>> pairs;
  auto add = [&](int a, int b) {
    const std::pair<int, int> p = {std::min(a, b), std::max(a, b)};
    if (a != b && !tried.count(p)) pairs.insert(p);
  };
  for (int u = 0; u < in.num_images; ++u) {
    if (registered.count(static_cast<uint32_t>(u + 1))) continue;
    const auto g = in.gps_enu(static_cast<uint32_t>(u + 1));
    if (g) {
      std::vector<std::pair<double, int>> by_distance;
      for (int v = 0; v < in.num_images; ++v) {
        if (v == u) continue;
        if (auto h = in.gps_enu(static_cast<uint32_t>(v + 1))) {
          by_distance.push_back({(*h - *g).head<2>().norm(), v});
        }
      }
      const size_t k = std::min(by_distance.size(), static_cast<size_t>(o.rescue_neighbors));
      std::partial_sort(by_distance.begin(), by_distance.begin() + static_cast<long>(k),
                        by_distance.end());
      for (size_t i = 0; i < k; ++i) add(u, by_distance[i].second);
    } else if (in.num_images <= o.rescue_exhaustive_max_images) {
      for (int v = 0; v < in.num_images; ++v) add(u, v);
    }
  }
  return {pairs.begin(), pairs.end()};
}

// Matches and verifies new pairs for the images outside `registered` (RescuePairs) into the
// database; counts them in *result.
Status AddRescuePairs(const CompletionInput& in, const CompletionOptions& o,
                      const std::set<uint32_t>& registered, CompletionResult* result) {
  HELIMAP_ASSIGN_OR_RETURN(colmap::Database db, colmap::Database::Open(in.database_path));
  std::set<std::pair<int, int>> tried;
  HELIMAP_ASSIGN_OR_RETURN(const auto matched, db.ReadMatchedPairs());
  for (const auto& p : matched) {
    tried.insert({static_cast<int>(p.image_id1) - 1, static_cast<int>(p.image_id2) - 1});
  }
  const auto pairs = RescuePairs(in, o, registered, tried);
  HLOG(INFO) << "rescue: " << in.num_images - static_cast<int>(registered.size())
             << " images not in the map, " << pairs.size() << " new pairs";
  if (pairs.empty()) return Status::Ok();
  HELIMAP_ASSIGN_OR_RETURN(MatchingImages images, in.load_images());
  PairMatchingOptions mo = in.matching;
  mo.verification.min_num_inliers = o.rescue_min_num_inliers;
  HELIMAP_ASSIGN_OR_RETURN(const auto matched_new, MatchAndVerify(images, pairs, mo));
  HELIMAP_ASSIGN_OR_RETURN(const long long verified, WriteMatchedPairs(&db, matched_new));
  result->rescue_pairs += static_cast<long long>(pairs.size());
  result->rescue_verified += verified;
  return Status::Ok();
}

std::set<uint32_t> ImageIds(const colmap::Reconstruction& r) {
  std::set<uint32_t> ids;
  for (const auto& [id, im] : r.images) ids.insert(id);
  return ids;
}

// Rescue pass: the mapper continues from `model_dir` with a lower registration threshold.
Expected<std::string> ContinueMapper(const CompletionInput& in, const CompletionOptions& o,
                                     const std::string& model_dir, int registered_before,
                                     CompletionResult* result) {
  const std::string out = in.work_dir + "/complete/rescued";
  HELIMAP_RETURN_IF_ERROR(FreshDir(out));
  MapperOptions mapper = in.mapper;
  mapper.abs_pose_min_num_inliers = o.rescue_abs_pose_min_num_inliers;
  mapper.multiple_models = false;
  std::vector<std::string> args = {
      "--database_path", in.database_path, "--image_path",  in.image_root,
      "--input_path",    model_dir,        "--output_path", out};
  for (const auto& f : MapperFlags(mapper)) args.push_back(f);
  Status run = RunColmapTool("mapper", args, in.work_dir + "/complete/rescue_mapper.log", mapper);
  if (!run.ok()) {
    HLOG(WARNING) << "rescue: " << run.message() << "; keeping the map without it";
    result->rescue_failure = run.message();
    return model_dir;
  }
  const std::string rescued = ModelIn(out);
  if (rescued.empty()) return model_dir;
  HELIMAP_ASSIGN_OR_RETURN(colmap::Reconstruction after, colmap::ReadBinaryModel(rescued));
  if (static_cast<int>(after.images.size()) <= registered_before) {
    HLOG(INFO) << "rescue: registered no further image; keeping the map";
    return model_dir;
  }
  HLOG(INFO) << "rescue: " << registered_before << " -> " << after.images.size()
             << " images registered";
  return rescued;
}

}  // namespace

Expected<CompletionResult> CompleteModels(const CompletionInput& in, const CompletionOptions& o) {
  HELIMAP_RETURN_IF_ERROR(o.Check());
  if (in.models.empty()) return Status::InvalidArgument("CompleteModels: no mapper model");
  CompletionResult result;
  std::vector<colmap::Reconstruction> models;
  for (const auto& m : in.models) {
    HELIMAP_ASSIGN_OR_RETURN(colmap::Reconstruction r, colmap::ReadBinaryModel(m.path));
    ModelPlacement p;
    p.model = static_cast<int>(models.size());
    p.num_images = static_cast<long long>(r.images.size());
    for (const auto& [id, im] : r.images) result.mapper_model_of.emplace(id, p.model);
    result.placements.push_back(p);
    models.push_back(std::move(r));
  }
  result.placements.front().placed = true;
  result.registered_mapper = static_cast<int>(models.front().images.size());
  std::string current = in.models.front().path;
  int registered = result.registered_mapper;
  // Pairs for the images outside the largest model first: they are the bridges of the merge.
  if ((o.rescue || (o.merge && models.size() > 1)) && registered < in.num_images) {
    result.rescue_ran = true;
    HELIMAP_RETURN_IF_ERROR(AddRescuePairs(in, o, ImageIds(models.front()), &result));
  }
  if (models.size() > 1 && o.merge) {
    HELIMAP_ASSIGN_OR_RETURN(const std::string merged, MergePass(in, models, &result));
    if (!merged.empty()) {
      HELIMAP_ASSIGN_OR_RETURN(colmap::Reconstruction m, colmap::ReadBinaryModel(ModelIn(merged)));
      current = ModelIn(merged);
      registered = static_cast<int>(m.images.size());
    }
  }
  result.registered_merged = registered;
  if (o.rescue && registered < in.num_images) {
    HELIMAP_ASSIGN_OR_RETURN(colmap::Reconstruction now, colmap::ReadBinaryModel(current));
    HELIMAP_RETURN_IF_ERROR(AddRescuePairs(in, o, ImageIds(now), &result));
    HELIMAP_ASSIGN_OR_RETURN(current, ContinueMapper(in, o, current, registered, &result));
    HELIMAP_ASSIGN_OR_RETURN(colmap::Reconstruction f, colmap::ReadBinaryModel(current));
    registered = static_cast<int>(f.images.size());
  }
  result.registered_final = registered;
  result.model_dir = current;
  return result;
}

Expected<std::map<uint32_t, std::string>> ExplainUnregistered(
    const colmap::Database& db, int num_images, const std::set<uint32_t>& registered,
    const std::map<uint32_t, int>& model_of, const std::vector<ModelPlacement>& placements) {
  HELIMAP_ASSIGN_OR_RETURN(const auto matched, db.ReadMatchedPairs());
  HELIMAP_ASSIGN_OR_RETURN(const auto verified, db.ReadVerifiedPairs());
  std::map<uint32_t, int> num_matched, num_verified, best_verified, best_raw;
  for (const auto& p : matched) {
    for (uint32_t id : {p.image_id1, p.image_id2}) {
      ++num_matched[id];
      best_raw[id] = std::max(best_raw[id], static_cast<int>(p.num_matches));
    }
  }
  std::map<uint32_t, int> verified_with_map;  // Verified pairs with an image of the map.
  for (const auto& p : verified) {
    for (uint32_t id : {p.image_id1, p.image_id2}) {
      ++num_verified[id];
      best_verified[id] = std::max(best_verified[id], static_cast<int>(p.num_matches));
      const uint32_t other = id == p.image_id1 ? p.image_id2 : p.image_id1;
      if (registered.count(other)) ++verified_with_map[id];
    }
  }
  std::map<uint32_t, std::string> why;
  for (uint32_t id = 1; id <= static_cast<uint32_t>(num_images); ++id) {
    if (registered.count(id)) continue;
    auto m = model_of.find(id);
    if (m != model_of.end() && m->second > 0 &&
        static_cast<size_t>(m->second) < placements.size()) {
      const ModelPlacement& p = placements[static_cast<size_t>(m->second)];
      why[id] = "in mapper model " + std::to_string(p.model) + " (" + std::to_string(p.num_images) +
                " images), which could not be joined to the map" +
                (p.reason.empty() ? std::string() : " (" + p.reason + ")");
    } else if (num_matched[id] == 0) {
      why[id] = "no pairs: no image was selected to match with it";
    } else if (num_verified[id] == 0) {
      why[id] = "pairs but no verified geometry: " + std::to_string(num_matched[id]) +
                " pairs matched, best " + std::to_string(best_raw[id]) +
                " putative matches, none passed two-view verification";
    } else if (verified_with_map[id] == 0) {
      why[id] = "verified only with images outside the map: " + std::to_string(num_verified[id]) +
                " verified pairs (best " + std::to_string(best_verified[id]) +
                " inliers), none with a registered image (a separate cluster, too small for a "
                "model of its own)";
    } else {
      why[id] = "verified but not registered: " + std::to_string(num_verified[id]) +
                " verified pairs (best " + std::to_string(best_verified[id]) +
                " inliers), too few 2D-3D correspondences for the mapper";
    }
  }
  return why;
}

}  // namespace mapbuilder
}  // namespace helimap
