#include <algorithm>
#include <nlohmann/json.hpp>

#include "base/logging.h"
#include "base/parallel.h"
#include "colmap_io/database.h"
#include "mapbuilder/feature_cache.h"
#include "mapbuilder/pair_selection.h"
#include "mapbuilder/stages.h"

namespace helimap {
namespace mapbuilder {
using nlohmann::json;

json MatchingKeyJson(const BuildOptions& o) {
  const features::MatcherOptions& m = o.matcher;
  const PairSelectionOptions& p = o.pairs;
  const VerificationOptions& v = o.verification;
  json matcher = {{"algorithm", features::MatchAlgorithmName(m.algorithm)},
                  {"num_trees", m.num_trees},
                  {"checks", m.checks},
                  {"lsh_tables", m.lsh_tables},
                  {"lsh_key_bits", m.lsh_key_bits},
                  {"lsh_multi_probe", m.lsh_multi_probe},
                  {"hierarchical_branching", m.hierarchical_branching},
                  {"hierarchical_leaf_size", m.hierarchical_leaf_size},
                  {"ratio_test", m.ratio_test},
                  {"ratio", m.ratio},
                  {"cross_check", m.cross_check},
                  {"min_distance_factor", m.min_distance_factor},
                  {"min_distance_floor", m.min_distance_floor},
                  {"seed", m.seed}};
  json pairs = {{"strategy", PairStrategyName(p.strategy)},
                {"exhaustive_max_images", p.exhaustive_max_images},
                {"sequential_overlap", p.sequential_overlap},
                {"spatial_num_neighbors", p.spatial_num_neighbors},
                {"spatial_max_distance_m", p.spatial_max_distance_m},
                {"spatial_sequential_overlap", p.spatial_sequential_overlap},
                {"retrieval_num_neighbors", p.retrieval_num_neighbors},
                {"retrieval_vocabulary_size", p.retrieval_vocabulary_size},
                {"retrieval_sample_per_image", p.retrieval_sample_per_image}};
  json verification = {
      {"max_error_px", v.max_error_px},         {"confidence", v.confidence},
      {"max_iterations", v.max_iterations},     {"min_num_inliers", v.min_num_inliers},
      {"min_inlier_ratio", v.min_inlier_ratio}, {"max_h_inlier_ratio", v.max_h_inlier_ratio}};
  // Spatial pairs come from GPS in the ENU frame, so the frame is read too.
  return {{"matcher", matcher},
          {"mutual_matches", o.mutual_matches},
          {"pairs", pairs},
          {"verification", verification},
          {"frame", GeoFrameKeyJson(o)}};
}

PairMatchingOptions MatchingOptionsOf(const BuildOptions& o) {
  PairMatchingOptions m;
  m.matcher = o.matcher;
  m.mutual_matches = o.mutual_matches;
  m.verification = o.verification;
  m.num_threads = o.num_threads;
  return m;
}

// The features of every database image (index u = id - 1) and their cameras' calibration.
Expected<MatchingImages> LoadMatchingImages(const std::string& work, const InputSet& input,
                                            const std::vector<int>& used, int threads) {
  const int n = static_cast<int>(used.size());
  MatchingImages m;
  m.features.resize(static_cast<size_t>(n));
  std::vector<Status> errs(static_cast<size_t>(n));
  ParallelFor(n, threads, [&](int u) {
    auto f =
        ReadFeatureFile(FeatureFilePath(work, static_cast<size_t>(used[static_cast<size_t>(u)])));
    if (f.ok()) {
      m.features[static_cast<size_t>(u)] = std::move(f).value();
    } else {
      errs[static_cast<size_t>(u)] = f.status();
    }
  });
  for (const auto& e : errs) HELIMAP_RETURN_IF_ERROR(e);
  for (int u = 0; u < n; ++u) {
    const auto& c = input.cameras[static_cast<size_t>(
        input.images[static_cast<size_t>(used[static_cast<size_t>(u)])].camera)];
    m.calibration.push_back(CalibrationMatrix(c.model, c.params));
  }
  return m;
}

namespace {

// What pair selection knows: GPS positions (none when no image has GPS) and, when the strategy
// may need retrieval, every image's descriptors (binary rows unpacked to floats).
PairSelectionInput MakePairSelectionInput(const BuildOptions& options, const InputSet& input,
                                          const FeaturesOutput& features, const GeoFrame& frame,
                                          const MatchingImages& mimages) {
  const auto& po = options.pairs;
  const auto& used = features.used;
  const int n = static_cast<int>(used.size());
  PairSelectionInput psi;
  psi.num_images = n;
  psi.is_video = input.is_video;
  bool any_gps = false;
  for (int u = 0; u < n; ++u) {
    psi.positions.push_back(frame.gps_enu[static_cast<size_t>(used[static_cast<size_t>(u)])]);
    any_gps = any_gps || psi.positions.back().has_value();
  }
  if (!any_gps) psi.positions.clear();
  const bool need_desc =
      po.strategy == PairStrategy::kRetrieval || (po.strategy == PairStrategy::kAuto && !any_gps &&
                                                  !input.is_video && n > po.exhaustive_max_images);
  if (need_desc) {
    for (int u = 0; u < n; ++u) {
      const auto& f = mimages.features[static_cast<size_t>(u)];
      if (f.info.type == features::DescriptorType::kBinary) {
        cv::Mat unpacked(f.descriptors.rows, f.descriptors.cols * 8, CV_32F);
        for (int r = 0; r < f.descriptors.rows; ++r) {
          const auto v = RowAsFloats(f.descriptors, r, f.info.type);
          std::copy(v.begin(), v.end(), unpacked.ptr<float>(r));
        }
        psi.descriptors.push_back(unpacked);
      } else {
        psi.descriptors.push_back(f.descriptors);
      }
    }
  }
  return psi;
}

}  // namespace

Expected<MatchingOutput> RunMatchingStage(const BuildOptions& options, const InputSet& input,
                                          const FeaturesOutput& features, const GeoFrame& frame,
                                          const std::string& key, StageContext* context) {
  MatchingOutput out;
  json j;
  if (context->state.Done("matching", key, &j)) {
    out.num_pairs = j.at("num_pairs");
    out.num_verified_pairs = j.at("num_verified_pairs");
    out.strategy = j.at("strategy");
    HLOG(INFO) << "matching: resumed (" << out.num_verified_pairs << " verified pairs)";
    return out;
  }
  const double t0 = Now();
  HELIMAP_ASSIGN_OR_RETURN(
      MatchingImages mimages,
      LoadMatchingImages(context->work, input, features.used, options.num_threads));
  const PairSelectionInput psi = MakePairSelectionInput(options, input, features, frame, mimages);
  HELIMAP_ASSIGN_OR_RETURN(PairSelectionResult pairs, SelectPairs(psi, options.pairs));
  out.strategy = PairStrategyName(pairs.strategy_used);
  out.num_pairs = static_cast<long long>(pairs.pairs.size());
  HLOG(INFO) << "matching: " << pairs.pairs.size() << " pairs (" << out.strategy << ")";
  HELIMAP_ASSIGN_OR_RETURN(std::vector<MatchedPair> matched,
                           MatchAndVerify(mimages, pairs.pairs, MatchingOptionsOf(options)));
  HELIMAP_ASSIGN_OR_RETURN(colmap::Database db, colmap::Database::Open(context->db_path));
  HELIMAP_RETURN_IF_ERROR(db.ClearMatches());
  HELIMAP_RETURN_IF_ERROR(db.ClearTwoViewGeometries());
  HELIMAP_ASSIGN_OR_RETURN(out.num_verified_pairs, WriteMatchedPairs(&db, matched));
  HLOG(INFO) << "matching: " << out.num_verified_pairs << " of " << pairs.pairs.size()
             << " pairs verified";
  if (out.num_verified_pairs == 0) {
    return Status::FailedPrecondition(
        "no image pair verified: the images do not overlap or are too different "
        "(check the input, or try --pairs exhaustive)");
  }
  HELIMAP_RETURN_IF_ERROR(context->state.Complete("matching", key, Now() - t0,
                                                  {{"num_pairs", out.num_pairs},
                                                   {"num_verified_pairs", out.num_verified_pairs},
                                                   {"strategy", out.strategy}}));
  return out;
}

}  // namespace mapbuilder
}  // namespace helimap
