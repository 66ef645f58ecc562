// Orbital consistency check of a map package (papers/001, "graph based localisation refinement by
// orbital images"), region by region:
//   1. The map's x/y extent is cut into regions of W x H metres (W about the camera's ground
//      footprint, H a traverse segment), visited in the order the flight first reaches them
//      (capture time of the images whose centres fall inside). Each landmark and each image
//      belongs to the region holding it (position / camera centre at the start of the check).
//   2. For a region, salient features (SIFT as in the paper, or SURF) are detected on the orbital
//      image and on a top-down view of the map resampled onto the orbital image's own pixel grid
//      (same scale). The top-down view is the map's orthophoto when one is given (the tiler's
//      orthomosaic or the per-tile ortho patches of a tiled package): it is area-averaged to the
//      orbital GSD and blurred by the orbital PSF before resampling, so that both images carry
//      the same band of spatial frequencies. Without an orthophoto, the region's landmarks are
//      rendered with their colours (sparse; far less repeatable). Only features inside the
//      region (grown by feature_margin_m) where the view has data, near the region's landmarks
//      (landmark_reach_m), take part; a region covered less than min_coverage is not scored.
//   3. The strongest max_features of each set are kept, the denser set is thinned to the other's
//      count, both minimum spanning trees are built and scored by the fraction of shared edges
//      (graph_match.h) under the map's current alignment; positions are orbital pixels and the
//      tolerance is edge_tolerance_px orbital pixels (i.e. tied to the orbital GSD).
//   4. Refinement of a failing region: robust ICP (icp2d.h) of map-view feature positions onto
//      orbital feature positions, started both from a similarity fitted to descriptor matches
//      (ratio test, RANSAC, cv::estimateAffinePartial2D) and from the last verified correction;
//      the candidate whose corrected view (the orthophoto warped by it) scores highest is the
//      region's correction, and it is kept only when that score reaches pass_threshold (the
//      region is then "corrected"). A region that does not pass keeps its geometry and is
//      "unverified": no correction of it is applied or propagated (issue 14: an unverified ICP
//      correction of 0.3 m / 3 deg / 5 % had made a rigid map non-rigid).
//   5. Consistency: the verified corrections (identity for regions that passed as they were)
//      are grouped, in visiting order, with the first group whose single least-squares
//      similarity reproduces every member's correction within agree_tolerance_px (RMS over the
//      member's landmarks); each group's similarity is re-scored on its members, and a member
//      that no longer passes under it is left unverified. By default one similarity is applied,
//      to the whole map (rigidly): that of the main group (most regions; ties: the identity). A
//      GPS registration error is removed, the map's shape never changes (measured on 20 oracle
//      cases, tests/geomatch/orbital_noharm; a non-rigid change on partial evidence had moved
//      cameras away from the truth on 9 of them). With `piecewise`, several groups (a drifted
//      segment) are applied group by group when afterwards the regions that do not pass hold at
//      most 10 % of the scored landmarks (else the rigid default is used).
//   6. Propagation (piecewise, several groups): regions without a verified correction (not scored,
//   or
//      unverified) take, point by point, the similarity of the group of the nearest verified
//      landmark, nearest in the map as it was before the check (a Voronoi partition by verified
//      landmarks): drift is spatially coherent, so a strip that the drift pushed past a grid line
//      (too narrow to be scored) belongs with the region it was pushed out of, and a step stays a
//      step. A region keeps the propagated correction only when it then passes or cannot be scored
//      at all.
//   7. Verdict: the map passes when at least one region was scored and every scored region
//      passes on the map as written; otherwise it is "unverified" (OrbitalCheckReport::verdict).
// Frames: the orbital image's geo-reference is its world_from_pixel affine (georef.h). When the
// package is geo-registered (featuredb::GeoFrame has_geo: ENU origin + enu_from_map similarity)
// and the orbital georef has a geo_origin, map points are taken to the orbital world frame through
// geodetic coordinates (map -> package ENU -> lat/lon/h -> orbital ENU); the check uses the x/y
// affine fitted to that mapping over the landmarks (OrbitalWorldFromMap). Otherwise the map frame
// is taken to be the orbital image's world frame (x east, y north; e.g. the simulator's world).
// Corrections are reported and applied in the package's map frame either way.
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "featuredb/map_data.h"
#include "features/feature_extractor.h"
#include "geomatch/georef.h"
#include "geomatch/icp2d.h"

namespace helimap::geomatch {

struct OrbitalCheckOptions {
  double roi_width_m = 0.0;   // Region width (x), metres; 0 = median ground footprint of images.
  double roi_height_m = 0.0;  // Region height (y), metres; 0 = roi_width_m.
  features::FeatureType detector = features::FeatureType::kSift;  // kSift (paper) or kSurf.
  double hessian_threshold = 400.0;  // SURF threshold when detector == kSurf; >= 0.
  int max_features = 400;            // Strongest features per image and region; >= 8.
  double edge_tolerance_px = 2.0;    // End-point tolerance of a shared edge, orbital pixels; > 0.
  // Shared-edge fraction at or above which a region passes. Measured on simulated maps: aligned
  // regions 0.25-0.5, regions off by 1 m 0.0-0.07 (docs/geomatch.md).
  double pass_threshold = 0.2;
  int min_features = 8;           // Fewer features (either set) leave a region unscored; >= 3.
  int min_landmarks = 50;         // Regions with fewer landmarks are skipped; >= 1.
  double margin_m = 1.5;          // Render / orbital window beyond the region, metres; >= 0.
  double feature_margin_m = 0.3;  // Features count up to this far outside the region, m; >= 0.
  double orbital_psf_px = 0.6;    // Gaussian PSF applied to the orthophoto view, orbital px.
  int score_features = 100;       // Strongest features per set entering the MST score; >= 3.
  // The score is the median over score_draws MST scores of the strongest n features, n spread
  // over [1 - score_spread, 1] * min(score_features, map features, orbital features)
  // (graph_match.h MedianMstSimilarity); 1 draw = one MST score of score_features.
  int score_draws = 9;            // Draws of the median score; >= 1.
  double score_spread = 0.4;      // Relative spread of the draws' feature counts; in [0, 0.9].
  double landmark_reach_m = 0.5;  // With an orthophoto: view used this near landmarks, m; > 0.
  double min_coverage = 0.4;      // Share of the region the view must cover to be scored.
  bool refine = true;             // Refine failing regions (false: score only).
  // Several groups of disagreeing corrections (a drifted segment) are applied group by group,
  // a non-rigid change, when afterwards regions that do not pass hold <= 10 % of the scored
  // landmarks (step 6); false (default):
  // only one similarity, to the whole map, which never changes the map's shape.
  bool piecewise = false;
  // With piecewise: extend the groups' corrections to the regions without one (step 6).
  bool propagate = true;
  double ransac_threshold_px = 3.0;  // Initial-alignment RANSAC threshold, orbital pixels; > 0.
  int min_ransac_inliers = 6;        // Fewer: start ICP from the identity; >= 3.
  IcpOptions icp = DefaultIcp();     // Robust ICP, in orbital pixels.
  // Reject a refinement whose translation exceeds this, metres (a wrong association); > 0.
  double max_correction_m = 5.0;
  // Two verified corrections agree (one similarity serves both) when it moves each region's
  // landmarks within this RMS of where the region's own correction puts them, orbital pixels;
  // > 0. About the edge tolerance: corrections that each pass lie within ~2 px of the truth.
  double agree_tolerance_px = 2.0;

  static IcpOptions DefaultIcp() {
    IcpOptions o;
    o.trim_fraction = 0.6;
    o.huber_delta = 1.0;
    o.max_pair_distance = 4.0;
    return o;
  }
  // Returns InvalidArgument naming the first field out of range.
  Status Check() const;
};

// What the check concluded about one region.
enum class RegionStatus {
  kNotScored,   // Too few landmarks, features or coverage; no evidence either way.
  kPassed,      // Passed as it was.
  kCorrected,   // Passes after a correction (its own, verified, or its group's).
  kPropagated,  // Not scored; took the correction of the nearest verified region.
  kUnverified,  // Scored and does not pass; its geometry is left as it was (or only moved
                // rigidly with the whole map).
};
const char* RegionStatusName(RegionStatus s);  // "not_scored", "passed", ...

// The outcome for one region.
struct RegionReport {
  int order = 0;                               // Position in the visiting order.
  int col = 0, row = 0;                        // Grid cell.
  std::array<double, 4> box_m = {0, 0, 0, 0};  // x0, y0, x1, y1 of the region, map metres.
  int num_landmarks = 0;
  int num_images = 0;
  int orbital_features = 0;   // Features of the orbital crop inside the coverage.
  int map_features = 0;       // Features of the top-down render inside the coverage.
  int ransac_inliers = 0;     // Descriptor matches consistent with the initial alignment.
  bool scored = false;        // False when skipped (too few landmarks or features).
  double score_before = 0.0;  // Shared-edge fraction of the map as it was.
  double score_icp = 0.0;     // Best ICP candidate's score (== score_before when not refined).
  double score_after = 0.0;   // On the map as written (== score_before when unchanged).
  bool refined = false;       // Its own ICP correction passed (verified).
  bool passed = false;        // Final score >= pass_threshold.
  RegionStatus status = RegionStatus::kNotScored;
  int group = -1;  // Index into OrbitalCheckReport::groups for verified regions.
  // The correction applied to the region, map frame (metres); identity when none.
  Similarity2d correction;
  int regions_corrected = 0;  // 1 when refined (kept for the report's format).
  // The region took the correction of the nearest verified regions (correction holds the one
  // applied to most of its landmarks), or moved with the whole map; counts of the points moved.
  bool propagated = false;
  int propagated_landmarks = 0;
  int propagated_images = 0;
  std::string note;  // Why a region was skipped, unverified or a correction not kept.
};

// How the package's map frame relates to the orbital image's world frame (x/y).
struct MapToOrbitalFrame {
  // world_x = a*x + b*y + c, world_y = d*x + e*y + f for map point (x, y).
  std::array<double, 6> world_from_map = {1, 0, 0, 0, 1, 0};
  bool geodetic = false;   // True: fitted through geodetic coordinates; false: identity.
  double fit_rms_m = 0.0;  // RMS residual of the affine fit over the landmarks, metres.
};

// Whether the map as written passed the check.
enum class MapVerdict {
  kPassed,      // At least one region scored, and every scored region passes.
  kUnverified,  // Some scored region does not pass, or no region could be scored.
};

struct OrbitalCheckReport {
  double roi_width_m = 0.0, roi_height_m = 0.0;  // Region size used.
  double pass_threshold = 0.0;                   // The threshold the verdict used.
  MapToOrbitalFrame frame;                       // Map frame -> orbital world frame used.
  std::vector<RegionReport> regions;             // In visiting order.
  // A group of verified regions whose corrections agree, and the one similarity applied to them.
  struct Group {
    Similarity2d correction;  // Map frame; identity for regions that passed as they were.
    int num_regions = 0;
  };
  std::vector<Group> groups;
  // How the groups were applied: "none", "rigid" (one similarity, the whole map), "per_group".
  std::string correction_mode = "none";
  int num_scored = 0, num_passed = 0, num_refined = 0, num_propagated = 0;
  int num_passed_before = 0;  // Regions passing on the map as it was.
  int num_unverified = 0;     // Scored regions that do not pass on the map as written.
  MapVerdict verdict = MapVerdict::kUnverified;
  bool corrected = false;  // The package was changed.
  // Changed, more regions pass than before, and none that passed before fails: the corrected
  // map is the one to use.
  bool improved = false;
};

// The map -> orbital world mapping used by CheckOrbital(): when package.geo_frame.has_geo and
// orbital.geo_origin are both set, the least-squares x/y affine of the exact chain map -> package
// ENU (enu_from_map) -> geodetic (GeodeticFromEnu at the package origin) -> orbital ENU
// (EnuFromGeodetic at the orbital origin), fitted over the landmarks (their own heights; up to
// 4096 of them, evenly strided); identity otherwise. InvalidArgument for an invalid GeoFrame or a
// geo origin on another ellipsoid (different a or f).
Expected<MapToOrbitalFrame> OrbitalWorldFromMap(const featuredb::MapPackage& package,
                                                const MapGeoref& orbital);

// A north-up orthophoto of the map (the tiler's orthomosaic or the mosaic of a tiled package's
// ortho patches), in the map frame of the package it belongs to.
struct MapOrthophoto {
  cv::Mat bgr;    // CV_8UC3 (OpenCV channel order).
  cv::Mat alpha;  // CV_8U, 0 where no image covered the pixel; empty = all covered.
  // x_map = a*u + b*v + c, y_map = d*u + e*v + f for COLMAP pixel (u, v) of `bgr`.
  std::array<double, 6> map_from_pixel = {1, 0, 0, 0, 1, 0};
};

// Mosaics the ortho patches stored in the tiles of `package` (tiler AttachOrthoPatches: crops of
// one mosaic on one grid) into one orthophoto. NotFound when no tile has a patch;
// InvalidArgument naming the tile for a patch that does not decode or is not on the grid of
// the first patch.
Expected<MapOrthophoto> OrthophotoFromTilePatches(const featuredb::MapPackage& package);

// Runs the check on `package` and applies the corrections to it in place (poses and landmark
// positions; nothing else changes, in particular ortho patches are left as they are).
// `orbital` is 8/16-bit grey or BGR; `georef` its world_from_pixel. `ortho` (may be null) is
// the map's top-down view in the package's map frame as given (before any correction); without
// it, landmarks are rendered. InvalidArgument for bad options or images; FailedPrecondition for a
// package without landmarks or not overlapping the orbital image.
Expected<OrbitalCheckReport> CheckOrbital(featuredb::MapPackage* package, const cv::Mat& orbital,
                                          const MapGeoref& georef,
                                          const OrbitalCheckOptions& options,
                                          const MapOrthophoto* ortho = nullptr);

// The region grid and ownership used by CheckOrbital(), exposed so that tests can inject drift
// into exactly one region.
struct RegionPlan {
  double roi_width_m = 0.0, roi_height_m = 0.0;
  double origin_x_m = 0.0, origin_y_m = 0.0;  // Minimum corner of the grid.
  int cols = 0, rows = 0;
  std::vector<int> order;                   // Cell ids (row * cols + col) in visiting order.
  std::vector<std::vector<int>> landmarks;  // Per cell id: landmark indices.
  std::vector<std::vector<int>> images;     // Per cell id: image indices.
};
Expected<RegionPlan> PlanRegions(const featuredb::MapPackage& package,
                                 const OrbitalCheckOptions& options);

// Applies x' = correction(x) (x/y), z' = z_ref + scale * (z - z_ref) to the given landmarks, and
// the same 3-D similarity to the given images' poses (centre moved, heading rotated).
void ApplyCorrection(const Similarity2d& correction, double z_ref_m,
                     const std::vector<int>& image_indices,
                     const std::vector<int>& landmark_indices, featuredb::MapPackage* package);

// Renders `landmark_indices` top-down with their colours on the pixel window `window` of the
// orbital grid described by `georef` (COLMAP pixel convention; pixel (c, r) of the result is
// orbital pixel (window.x + c, window.y + r)). `coverage` receives 255 where a landmark fell.
cv::Mat RenderLandmarksTopDown(const featuredb::MapPackage& package,
                               const std::vector<int>& landmark_indices, const MapGeoref& georef,
                               const cv::Rect& window, cv::Mat* coverage);

// One line per region and a verdict line, for the CLI and logs.
std::string FormatReport(const OrbitalCheckReport& report);

// The report as a JSON object (docs/geomatch.md, "Report"): verdict, corrected, improved, the
// counts, the groups' corrections and one object per region.
std::string ReportToJson(const OrbitalCheckReport& report);

}  // namespace helimap::geomatch
