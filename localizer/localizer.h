// The rover's localizer: one query image against a copter-generated map package, and the
// observation model that turns such a result into a particle-filter likelihood.
//
// LocalizeImage() runs the rover paper's similarity pipeline (Sec. 3):
//   1. select the tiles to search (all, or those meeting a prior disc);
//   2. extract features with the configuration stored in the package (optionally on a bird's-eye
//      warp of the oblique rover view, geometry.h);
//   3. nearest neighbours among the tiles' landmark descriptors (prebuilt index blobs when the
//      package has them, else an index built on first use): the 2 nearest per tile, merged over
//      all searched tiles (a landmark in several overlapping tiles once), then Lowe's ratio test
//      on the two nearest distinct landmarks of the whole search;
//   4. expand each matched landmark to its observations (track: map image, keypoint) and group the
//      correspondences by map image;
//   5-7. per map image RANSAC, weak-match rejection, average Hausdorff score, p(z | x_i)
//      (image_similarity.h);
//   8. PnP + RANSAC against the matched landmarks' 3-D positions for a metric pose (pnp.h).
// Nothing throws; a query that matches nothing returns localized == false with a reason.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "base/status.h"
#include "features/matcher.h"
#include "localizer/geometry.h"
#include "localizer/image_similarity.h"
#include "localizer/particle_filter.h"
#include "localizer/pnp.h"

namespace helimap {
namespace localizer {

// An extra contrast step the rover may apply to its query (after the bird's-eye warp, before the
// package's own equalization and detection). The map is fixed; these only change which query
// points are detected and how the image looks to the descriptor, never the descriptor itself.
enum class QueryContrast {
  kNone,   // The query as the package's feature configuration processes it.
  kClahe,  // CLAHE (features::ClaheParams defaults) on the query.
  // Local contrast normalization: (I - G*I) / sqrt(G*(I - G*I)^2 + eps) with a Gaussian G of
  // QueryOptions::local_contrast_sigma_px, rescaled to 128 +- 40 per unit: removes the smooth
  // shading that a change of sun direction puts on the ground.
  kLocalContrast,
};

// Rover-side settings of the query's feature detection (the package's configuration otherwise).
struct QueryOptions {
  QueryContrast contrast = QueryContrast::kNone;  // Extra contrast step on the query.
  double local_contrast_sigma_px = 6.0;  // kLocalContrast: Gaussian sigma, query pixels (> 0).
  // SURF Hessian threshold for the query (SURF packages only); 0 = the package's. A lower one finds
  // more query points under a changed illumination; the descriptors stay comparable.
  double hessian_threshold = 0.0;
  int max_features = -1;  // Strongest query points kept; -1 = the package's, 0 = all.
  Status Check() const;
};

// A rover-side fallback for queries whose matches are too few and too wrong for per-image RANSAC
// (e.g. a strong change of sun direction between the map flight and the traverse): with the
// bird's-eye view every query feature has a known ground point in the body frame, and the scale
// between the body frame and the map is 1, so the rover pose (x, y, heading) is a 2-D rigid
// transform between query ground points and the matched landmarks' (x, y). It is estimated by a
// 2-point RANSAC over the nearest landmark of every query feature, without the ratio test (the
// correct matches are then still there, at a few per cent), and used as the pose when PnP has none.
struct GroundRansacOptions {
  bool enabled = true;         // Run it (bird's-eye mode only, when PnP has no pose).
  int max_iterations = 20000;  // 2-point samples.
  double inlier_m = 0.1;       // Inlier distance on the ground, metres (> 0).
  int min_inliers = 10;        // Fewer: no pose.
  // The pose is accepted only when its inlier count beats the best pose at least
  // min_separation_m away by this factor (repetitive ground gives several near-equal poses).
  double min_margin = 1.5;
  double min_separation_m = 0.5;  // See min_margin, metres.
  Status Check() const;
};

// A cheaper first attempt for a query with many points: its `max_features` strongest points
// searched with `checks` (instead of all points and matcher.checks). Its result is kept when it
// has a PnP pose with at least `accept_pnp_inliers` inliers (after per-image RANSAC, so an
// unambiguous view); otherwise the query is localized again with all points and the full search
// (the extraction is not repeated; the timings include both passes). Well-textured views are
// decided by the first pass (the registrator benchmark, docs/localizer.md: 67 -> 51 ms per query
// on a 1326-image map at the same recall); hard ones (a changed sun, poor texture, aliasing) get
// the full search as before.
struct FastPassOptions {
  bool enabled = true;
  int max_features = 800;        // Strongest query points searched in the first pass.
  int checks = 32;               // Search effort of the first pass (matcher.checks: the full one).
  int accept_pnp_inliers = 100;  // PnP inliers that end the query after the first pass.
  Status Check() const;
};

struct LocalizerOptions {
  features::MatcherOptions matcher;   // Search and ratio test (ratio 0.8 by default); the ratio
                                      // test runs across all searched tiles; no cross check.
  QueryOptions query;                 // Rover-side query detection (defaults: the package's).
  GroundRansacOptions ground_ransac;  // Ratio-free ground-plane pose fallback.
  FastPassOptions fast_pass;          // Lighter first search for queries with many points.
  ImageSimilarityScorer::Options similarity;  // Per-image RANSAC and weak-match rejection.
  PnpOptions pnp;                             // Metric pose.
  bool estimate_pose = true;                  // Run PnP (step 8).
  // Warp the query to a bird's-eye view first (inverse perspective mapping). On the simulated
  // Mars yard this is what makes oblique rover views match nadir aerial images at all (see
  // docs/localizer.md); in this mode the per-image transform is affine whatever similarity.model
  // says (a bird's-eye view and a nadir image of the ground differ by a similarity).
  bool birds_eye = true;
  CameraMount mount;  // Needed for the bird's-eye view and the rover pose.
  // Derive the bird's-eye grid from the camera, the mount and the map: from the image's bottom
  // edge to the ground seen by its top row (at most look_max_range_m), the lateral extent seen
  // there, at the map images' median ground sample distance. False: use birds_eye_options.
  bool birds_eye_auto = true;
  BirdsEyeOptions birds_eye_options;  // Grid of the bird's-eye view when not auto.
  int max_candidates = 20;            // Strong map images reported, best first.
  double look_max_range_m = 8.0;      // Range limit of the look point and of the auto bird's-eye
                                      // grid, metres (> 0).
  double heading_baseline_m = 0.5;    // Ground distance between the two points giving a candidate's
                                      // heading, metres (> 0).
  Status Check() const;
};

// A map camera location the query resembles.
struct CandidateLocation {
  uint32_t image_id = 0;
  std::string image_name;
  double probability = 0.0;  // p(z | x_i), Eq. 3.
  int num_inliers = 0;
  double hausdorff_avg_px = 0.0;
  Eigen::Vector3d camera_center_m = Eigen::Vector3d::Zero();  // Aerial camera centre, map frame.
  // Where the aerial camera's optical axis meets the ground (z = the map's ground height there).
  Eigen::Vector2d footprint_center_m = Eigen::Vector2d::Zero();
  // Where the query's look point lands in the map, through this image's transform T; equals the
  // footprint centre when the transform cannot be inverted.
  Eigen::Vector2d observed_look_point_m = Eigen::Vector2d::Zero();
  // The rover heading this image's transform implies: the map direction of the query's forward
  // axis (the look point and a point `heading_baseline_m` further ahead, both carried through
  // T^-1 and ray-cast to the ground). Valid when has_heading.
  bool has_heading = false;
  double observed_heading_rad = 0.0;
};

// Wall-clock time of each stage, milliseconds.
struct LocalizationTimings {
  double extract_ms = 0, match_ms = 0, score_ms = 0, pnp_ms = 0, total_ms = 0;
};

// One query feature matched to a landmark (after the ratio test).
struct QueryMatch {
  cv::Point2f query_px;         // In the query image (its bird's-eye warp when birds_eye).
  uint32_t landmark_index = 0;  // Package landmark index.
  float distance = 0.0f;        // Descriptor distance (common units across tiles).
};

struct LocalizationResult {
  bool localized = false;  // At least one map image passed weak-match rejection.
  std::string message;     // Why not, when !localized.
  int num_query_features = 0;
  int num_matches = 0;              // Query -> landmark matches after the ratio test.
  std::vector<QueryMatch> matches;  // Those matches, by query feature index (diagnostics).
  int num_tiles_searched = 0;
  // Of them, tiles searched with what the package stores (its prebuilt index blob, or PQ codes
  // searched by ADC), so with no index build on the rover; and tiles whose search rows are
  // compressed (a codec in the tile: u8, PCA or product quantization).
  int num_tiles_prebuilt_index = 0;
  int num_tiles_compressed = 0;
  std::vector<CandidateLocation> candidates;  // Sorted by probability, descending.
  std::optional<PnpResult> pnp;               // Set when a PnP pose passed its thresholds.
  // The 2D-3D matches PnP ran on (diagnostics, benchmarks): landmark positions in the map frame and
  // their pixels in the rover image (undistorted in bird's-eye mode, where PnP's camera has no
  // distortion). Empty when PnP did not run.
  std::vector<Eigen::Vector3d> pnp_points_m;
  std::vector<cv::Point2f> pnp_pixels;
  std::optional<Pose2> rover_pose;  // From the PnP pose and the mount, else the
                                    // ground-plane RANSAC pose when enabled.
  int ground_ransac_inliers = 0;    // Inliers of the ground-plane pose (0: none).
  bool fast_pass = false;  // Decided by the fast first pass (FastPassOptions) on fewer points.
  Eigen::Matrix3d rover_pose_covariance = Eigen::Matrix3d::Zero();
  LocalizationTimings timings;
};

// A localizer over one package. Open() maps the package and reads only its metadata and image
// records; tiles' indices are loaded (or built) on first use, once per tile. Thread-safe:
// LocalizeImage() may be called concurrently on one localizer, and each call's result is the one
// a sequential call would give (tests/localizer: LocalizerTest.ConcurrentQueriesGiveTheSequential
// Results; queries per second at 1 and 2 threads: `bench_localizer throughput`).
class Localizer {
 public:
  static Expected<Localizer> Open(const std::string& package_path, const LocalizerOptions& options);
  Localizer(Localizer&&) noexcept;
  Localizer& operator=(Localizer&&) noexcept;
  ~Localizer();

  // Localizes one image (grey or BGR, 8 bit) taken by `camera`; `prior` (may be null) restricts
  // the search to tiles meeting the disc. Errors only for bad input or a corrupt package.
  Expected<LocalizationResult> LocalizeImage(const cv::Mat& image, const CameraIntrinsics& camera,
                                             const PriorRegion* prior) const;

  // The median ground sample distance of the map images, metres per pixel (camera height above
  // the ground under it / focal length).
  double map_gsd_m_per_px() const;
  // The bird's-eye grid LocalizeImage() uses for `camera` (auto or options.birds_eye_options).
  Expected<BirdsEyeView> BirdsEyeFor(const CameraIntrinsics& camera) const;
  // The map's ground-plane extent (landmark bounding box), for the filter.
  MapBounds bounds() const;
  // The ground height at (x, y): the elevation model when the package has one, else the median
  // landmark height.
  double GroundHeight(double x_m, double y_m) const;
  const LocalizerOptions& options() const;
  // Landmark positions (x, y, z), for plotting.
  std::vector<Eigen::Vector3d> LandmarkPositions() const;

 private:
  struct Impl;
  explicit Localizer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// How a metric rover pose (PnP, or the ground-plane RANSAC) enters the filter.
enum class PoseFusion {
  // A Gaussian measurement of (x, y, heading) with the pose's own covariance plus the floors
  // pose_min_sigma_*, multiplied into the weights next to the similarity likelihood, robust and
  // gated (PoseMeasurement, particle_filter.h). Issue 14 item 2.
  kMeasurement,
  // The former model: an additive term pnp_weight N(x; pose, Sigma + pnp_min_sigma_*^2) inside
  // the likelihood (kept for comparison; its 0.03 rad floor leaves the heading to odometry).
  kLikelihoodTerm,
};

// The observation model: how likely an image observation is at a particle's pose.
struct ObservationModelOptions {
  double sigma_m = 2.0;  // Gaussian kernel between look points, metres.
  double floor = 0.02;   // Likelihood where no candidate is near (robustness), >= 0.
  PoseFusion pose_fusion = PoseFusion::kMeasurement;  // How the metric pose enters.
  // kMeasurement: floors added to the pose covariance (its first-order covariance does not see
  // the map's own errors): metres and radians, > 0.
  double pose_min_sigma_m = 0.03;
  double pose_min_sigma_rad = 0.005;
  double pnp_weight = 20.0;         // kLikelihoodTerm: weight of the pose term, >= 0.
  double pnp_min_sigma_m = 0.2;     // Floors of the pose uncertainty of kLikelihoodTerm and of the
  double pnp_min_sigma_rad = 0.03;  // pose hypothesis, metres and radians, > 0.
  // Heading kernel of a candidate term, exp((cos(d) - 1) / sigma^2) with d the difference between
  // the particle's heading and the candidate's observed heading; 0 ignores candidates' headings.
  // Also the heading spread of candidate hypotheses. A candidate's heading is good to 0.5 deg
  // (median) / 3 deg (p95) on the simulated yard (bench_localizer heading); 0.35 rad (20 deg)
  // left the heading without PnP to odometry and particle luck, 3-8 deg off for ten updates.
  double heading_sigma_rad = 0.1;
  int max_candidate_hypotheses = 3;  // Best candidates offered as pose hypotheses (0 = none).
  double candidate_hypothesis_weight = 0.2;  // Their weight relative to a PnP hypothesis (1), > 0.
  Status Check() const;
};

// likelihood(x) = floor + sum_i p(z | x_i) K(|look(x) - o_i|) H(heading(x) - h_i)
//                 [+ pnp_weight N(x; pose_pnp, Sigma) with PoseFusion::kLikelihoodTerm],
// where look(x) is where a rover at x looks (LookPointInBody, the ground ahead, not the rover's own
// position), o_i the candidate's observed look point, h_i its observed heading, K a Gaussian of
// sigma_m with peak 1, H the heading kernel (heading_sigma_rad; 1 when the candidate has no heading
// or the kernel is off) and N a peak-1 Gaussian in (x, y, heading). The returned functor copies
// what it needs.
LikelihoodFunction MakeLikelihood(const LocalizationResult& result,
                                  const Eigen::Vector2d& look_point_in_body,
                                  const ObservationModelOptions& options);

// The metric pose of `result` (PnP, else the ground-plane RANSAC) as a filter measurement, its
// covariance plus the pose_min_sigma_* floors; nothing without a pose or with kLikelihoodTerm.
std::optional<PoseMeasurement> MakePoseMeasurement(const LocalizationResult& result,
                                                   const ObservationModelOptions& options);

// Pose suggestions for the filter (sensor resetting): the PnP pose, when there is one and
// `include_pose`, and the rover poses implied by the best `max_candidate_hypotheses` candidates
// with a heading (the rover placed so that its look point lands on o_i with heading h_i).
std::vector<PoseHypothesis> MakeHypotheses(const LocalizationResult& result,
                                           const Eigen::Vector2d& look_point_in_body,
                                           const ObservationModelOptions& options,
                                           bool include_pose = true);

}  // namespace localizer
}  // namespace helimap
