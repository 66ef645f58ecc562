// The orbital check's report as text (FormatReport) and JSON (ReportToJson); orbital_check.h.
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "geomatch/orbital_check.h"

namespace helimap::geomatch {

const char* RegionStatusName(RegionStatus s) {
  switch (s) {
    case RegionStatus::kNotScored:
      return "not_scored";
    case RegionStatus::kPassed:
      return "passed";
    case RegionStatus::kCorrected:
      return "corrected";
    case RegionStatus::kPropagated:
      return "propagated";
    case RegionStatus::kUnverified:
      return "unverified";
  }
  return "?";
}

namespace {

const char* VerdictName(MapVerdict v) { return v == MapVerdict::kPassed ? "passed" : "unverified"; }

std::string FormatSimilarity(const Similarity2d& c) {
  char buf[120];
  std::snprintf(buf, sizeof(buf), "(%.3f, %.3f, %.3f, %.4f)", c.t.x(), c.t.y(),
                c.angle_rad * 180.0 / M_PI, c.scale);
  return buf;
}

nlohmann::json SimilarityJson(const Similarity2d& c) {
  return {{"dx_m", c.t.x()},
          {"dy_m", c.t.y()},
          {"rotation_deg", c.angle_rad * 180.0 / M_PI},
          {"scale", c.scale}};
}

}  // namespace

std::string FormatReport(const OrbitalCheckReport& report) {
  std::string out =
      report.frame.geodetic ? "map frame -> orbital frame through geodetic coordinates\n" : "";
  char buf[400];
  std::snprintf(buf, sizeof(buf),
                "regions of %.2f x %.2f m; scored %d, passed %d (before the check %d), refined %d, "
                "propagated %d, unverified %d\n"
                "order cell   landmarks feat(map/orb) before    icp  after status      "
                "correction (dx_m, dy_m, rot_deg, scale)\n",
                report.roi_width_m, report.roi_height_m, report.num_scored, report.num_passed,
                report.num_passed_before, report.num_refined, report.num_propagated,
                report.num_unverified);
  out += buf;
  for (const RegionReport& r : report.regions) {
    std::snprintf(buf, sizeof(buf), "%5d %2d,%-2d %9d %6d/%-6d %6.3f %6.3f %6.3f %-11s ", r.order,
                  r.col, r.row, r.num_landmarks, r.map_features, r.orbital_features, r.score_before,
                  r.score_icp, r.score_after, RegionStatusName(r.status));
    out += buf;
    const bool moved = r.refined || r.propagated || r.group >= 0;
    if (moved) out += FormatSimilarity(r.correction);
    if (r.refined) out += " own ICP";
    if (r.group >= 0) out += " group " + std::to_string(r.group);
    if (r.propagated) {
      out += ", " + std::to_string(r.propagated_landmarks) + " landmarks, " +
             std::to_string(r.propagated_images) + " images moved";
    }
    if (!r.note.empty()) out += (moved ? "; " : "") + r.note;
    out += "\n";
  }
  for (size_t g = 0; g < report.groups.size(); ++g) {
    out += "group " + std::to_string(g) + ": " + std::to_string(report.groups[g].num_regions) +
           " region(s), correction " + FormatSimilarity(report.groups[g].correction) + "\n";
  }
  std::snprintf(
      buf, sizeof(buf), "verdict: %s (%d of %d scored regions pass); map %s%s\n",
      VerdictName(report.verdict), report.num_passed, report.num_scored,
      report.corrected ? ("corrected (" + report.correction_mode + ")").c_str() : "unchanged",
      report.corrected ? (report.improved ? ", improved" : ", not improved") : "");
  out += buf;
  return out;
}

std::string ReportToJson(const OrbitalCheckReport& report) {
  nlohmann::json j;
  j["verdict"] = VerdictName(report.verdict);
  j["corrected"] = report.corrected;
  j["improved"] = report.improved;
  j["correction_mode"] = report.correction_mode;
  j["pass_threshold"] = report.pass_threshold;
  j["roi_m"] = {report.roi_width_m, report.roi_height_m};
  j["geodetic_frame"] = report.frame.geodetic;
  j["num_regions"] = report.regions.size();
  j["num_scored"] = report.num_scored;
  j["num_passed"] = report.num_passed;
  j["num_passed_before"] = report.num_passed_before;
  j["num_refined"] = report.num_refined;
  j["num_propagated"] = report.num_propagated;
  j["num_unverified"] = report.num_unverified;
  j["groups"] = nlohmann::json::array();
  for (const OrbitalCheckReport::Group& g : report.groups) {
    nlohmann::json o = SimilarityJson(g.correction);
    o["num_regions"] = g.num_regions;
    j["groups"].push_back(o);
  }
  j["regions"] = nlohmann::json::array();
  for (const RegionReport& r : report.regions) {
    nlohmann::json o;
    o["order"] = r.order;
    o["cell"] = {r.col, r.row};
    o["box_m"] = r.box_m;
    o["landmarks"] = r.num_landmarks;
    o["images"] = r.num_images;
    o["features"] = {{"map", r.map_features}, {"orbital", r.orbital_features}};
    o["status"] = RegionStatusName(r.status);
    o["scored"] = r.scored;
    o["passed"] = r.passed;
    o["refined"] = r.refined;
    o["propagated"] = r.propagated;
    o["score_before"] = r.score_before;
    o["score_icp"] = r.score_icp;
    o["score_after"] = r.score_after;
    o["group"] = r.group;
    o["correction"] = SimilarityJson(r.correction);
    o["note"] = r.note;
    j["regions"].push_back(o);
  }
  return j.dump(2) + "\n";
}

}  // namespace helimap::geomatch
