#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "base/file_util.h"
#include "colmap_io/database.h"
#include "mapbuilder/report.h"
#include "mapbuilder/stages.h"

namespace helimap {
namespace mapbuilder {
using nlohmann::json;

namespace {

// report->images (per used image: features, registration, observations, GPS residual, why it is
// not in the map); the registered camera centres and, when geo-registered, their GPS positions.
Status CollectOutcomes(const InputSet& input, const FeaturesOutput& features, const GeoFrame& frame,
                       const GeorefOutput& georef, const colmap::Reconstruction& rec,
                       const std::string& db_path, BuildReport* report,
                       std::vector<Eigen::Vector3d>* cam_centres,
                       std::vector<Eigen::Vector3d>* gps_positions) {
  const std::vector<int>& used = features.used;
  const json residuals = georef.figures.value("residuals_m", json::object());
  std::map<uint32_t, std::string> why_not;
  {
    std::set<uint32_t> registered;
    for (const auto& [id, im] : rec.images) registered.insert(id);
    HELIMAP_ASSIGN_OR_RETURN(colmap::Database db, colmap::Database::Open(db_path));
    HELIMAP_ASSIGN_OR_RETURN(
        why_not,
        ExplainUnregistered(db, static_cast<int>(used.size()), registered,
                            report->completion.mapper_model_of, report->completion.placements));
  }
  for (size_t u = 0; u < used.size(); ++u) {
    const uint32_t id = static_cast<uint32_t>(u + 1);
    const auto& item = input.images[static_cast<size_t>(used[u])];
    ImageOutcome io;
    io.name = item.name;
    io.num_features = features.num_features[static_cast<size_t>(used[u])];
    io.has_gps = item.gps.has_value();
    if (auto m = report->completion.mapper_model_of.find(id);
        m != report->completion.mapper_model_of.end()) {
      io.mapper_model = m->second;
    }
    if (auto w = why_not.find(id); w != why_not.end()) io.reason = w->second;
    auto it = rec.images.find(id);
    if (it != rec.images.end()) {
      io.registered = true;
      for (const auto& p2 : it->second.points2d) io.num_observations += p2.has_point3d() ? 1 : 0;
      const auto c = colmap::ImageCentre(it->second);
      cam_centres->push_back({c[0], c[1], c[2]});
      if (residuals.contains(std::to_string(id))) {
        io.gps_residual_m = residuals.at(std::to_string(id));
      }
      if (report->geo_registered) {
        if (auto g = frame.gps_enu[static_cast<size_t>(used[u])]) gps_positions->push_back(*g);
      }
    }
    report->images.push_back(io);
  }
  return Status::Ok();
}

// report.json: the report's figures, the georef marker and the stage timings.
json ReportJson(const BuildOptions& options, const GeorefOutput& georef,
                const BuildReport& report) {
  json r;
  r["package"] = report.package_path;
  r["images_offered"] = report.num_input_images;
  r["images_used"] = report.num_used_images;
  r["images_registered"] = report.num_registered;
  r["skipped"] = json::array();
  for (const auto& s : report.skipped)
    r["skipped"].push_back({{"name", s.name}, {"reason", s.reason}});
  r["complete"] = report.complete;
  if (!report.complete) r["failure"] = report.failure;
  r["min_registered"] = options.min_registered;
  r["models"] = report.num_models;
  r["model_sizes"] = report.model_sizes;
  r["completion"] = CompletionToJson(report.completion);
  r["completion"].erase("mapper_model_of");
  r["not_in_map"] = json::array();
  for (const auto& io : report.images) {
    if (!io.registered) r["not_in_map"].push_back({{"name", io.name}, {"reason", io.reason}});
  }
  for (const auto& sk : report.skipped) {
    r["not_in_map"].push_back({{"name", sk.name}, {"reason", "skipped: " + sk.reason}});
  }
  r["landmarks"] = report.num_landmarks;
  r["mean_reprojection_error_px"] = report.mean_reprojection_error_px;
  r["mean_track_length"] = report.mean_track_length;
  json hist = json::object();
  for (const auto& [len, count] : report.track_length_histogram) {
    hist[len >= 10 ? std::string(">=10") : std::to_string(len)] = count;
  }
  r["track_length_histogram"] = hist;
  r["pairs"] = {{"strategy", report.pair_strategy},
                {"selected", report.num_pairs},
                {"verified", report.num_verified_pairs}};
  r["georef"] = georef.figures;
  r["georef"].erase("hash");
  r["georef"].erase("complete");
  r["images"] = json::array();
  for (const auto& io : report.images) {
    r["images"].push_back({{"name", io.name},
                           {"registered", io.registered},
                           {"features", io.num_features},
                           {"observations", io.num_observations},
                           {"has_gps", io.has_gps},
                           {"mapper_model", io.mapper_model},
                           {"reason", io.reason},
                           {"gps_residual_m", io.gps_residual_m}});
  }
  double total = 0;
  for (const auto& t : report.timings) {
    r["timings_s"][t.stage] = {{"seconds", t.seconds}, {"resumed", t.resumed}};
    total += t.seconds;
  }
  r["total_s"] = total;
  return r;
}

}  // namespace

Status RunReportStage(const BuildOptions& options, const InputSet& input,
                      const FeaturesOutput& features, const GeoFrame& frame,
                      const GeorefOutput& georef, const PackageOutput& package,
                      StageContext* context, BuildReport* report) {
  const double t0 = Now();
  const colmap::Reconstruction& rec = package.model;
  std::vector<Eigen::Vector3d> cam_centres, gps_positions;
  HELIMAP_RETURN_IF_ERROR(CollectOutcomes(input, features, frame, georef, rec, context->db_path,
                                          report, &cam_centres, &gps_positions));
  report->report_json_path = context->work + "/report.json";
  report->report_png_path = context->work + "/report.png";
  {
    TopViewInput tv;
    tv.camera_centres = cam_centres;
    if (gps_positions.size() == cam_centres.size()) tv.gps_positions = gps_positions;
    for (const auto& [pid, p] : rec.points3d) {
      tv.points.push_back({p.xyz[0], p.xyz[1], p.xyz[2]});
      tv.colors.push_back(p.rgb);
    }
    char title[256];
    std::snprintf(title, sizeof(title), "%s: %d/%d images registered, %lld landmarks, %s",
                  package.dataset_name.c_str(), report->num_registered, report->num_input_images,
                  report->num_landmarks, report->georef_method.c_str());
    tv.title = title;
    HELIMAP_RETURN_IF_ERROR(WriteTopViewPng(tv, report->report_png_path));
  }
  report->timings.push_back({"report", Now() - t0, false});
  return WriteFileAtomically(report->report_json_path,
                             ReportJson(options, georef, *report).dump(2));
}

}  // namespace mapbuilder
}  // namespace helimap
