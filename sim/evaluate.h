// Evaluation of estimated poses against a simulated scene's ground truth (the `evaluate` CLI).
//
// Estimate file (CSV, written e.g. by the localizer), one row per estimate, with a header naming
// the columns; the first three are required, the others optional and recognised by name, any order:
//   name_or_step,x_m,y_m[,z_m][,heading_rad][,converged]
// `name_or_step` is a rover step number ("12"), a rover image name ("000012.png", optionally with a
// directory, e.g. "rover/images/000012.png") or an aerial image name prefixed by "aerial/"
// ("aerial/images/000003.png"; a bare name that is not a rover frame is looked up among the aerial
// stills too). Positions are world metres; heading_rad is the rover body heading (angle of body x
// from world +x, CCW). `converged` is 0/1: whether a particle filter declared convergence at this
// update. Rows are taken as consecutive filter updates in file order.
//
// Errors: the position error is horizontal (x, y), in metres; the z error is reported separately
// when z_m is given; the heading error is |wrap(estimate - truth)|. Percentiles use linear
// interpolation between order statistics (numpy's default). Recall at (T m, A deg) is the
// percentage of estimates whose position error < T and, when the file has headings and the truth
// has one, heading error < A.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace sim {

// One row of an estimate file.
struct PoseEstimate {
  std::string key;  // name_or_step as written.
  double x_m = 0, y_m = 0;
  double z_m = std::numeric_limits<double>::quiet_NaN();          // NaN when absent.
  double heading_rad = std::numeric_limits<double>::quiet_NaN();  // NaN when absent.
  int converged = -1;                                             // -1 absent, else 0/1.
};

// Reads an estimate CSV; errors name the file, the line and the problem.
Expected<std::vector<PoseEstimate>> ReadEstimates(const std::string& path);
Expected<std::vector<PoseEstimate>> ParseEstimates(const std::string& text,
                                                   const std::string& origin);

// One true frame of a scene.
struct TruthFrame {
  std::string name;  // Image name.
  bool aerial = false;
  int step = -1;  // Rover step, -1 for aerial stills.
  double x_m = 0, y_m = 0, z_m = 0;
  double heading_rad = std::numeric_limits<double>::quiet_NaN();  // Rover body heading.
};

// The truth of a scene folder: rover path (+ image names) and aerial camera centres.
struct GroundTruth {
  std::string dir;
  std::vector<TruthFrame> rover;
  std::vector<TruthFrame> aerial;
  // Finds the frame an estimate key refers to; nullptr if none.
  const TruthFrame* Find(const std::string& key) const;
};

// Reads DIR/rover/path.csv, DIR/rover/poses.csv and DIR/aerial/poses.csv (the aerial part is
// optional).
Expected<GroundTruth> ReadGroundTruth(const std::string& dir);

struct EvaluationOptions {
  double wrong_place_m = 2.0;  // A converged estimate farther than this is "converged wrongly".
  double settle_m = 0.5;       // For the error-based settling figure.
  Status Check() const;
};

// Error of one estimate.
struct FrameError {
  std::string key;
  int step = -1;
  double truth_x_m = 0, truth_y_m = 0, est_x_m = 0, est_y_m = 0;
  double position_error_m = 0;                                  // Horizontal.
  double z_error_m = std::numeric_limits<double>::quiet_NaN();  // |dz| when z given.
  double heading_error_rad = std::numeric_limits<double>::quiet_NaN();
  int converged = -1;
};

struct EvaluationResult {
  std::vector<FrameError> frames;  // In estimate-file order.
  int unmatched = 0;               // Estimate rows whose key is not in the truth.
  double median_position_m = 0, p95_position_m = 0, max_position_m = 0;
  double median_heading_deg = std::numeric_limits<double>::quiet_NaN();
  double p95_heading_deg = std::numeric_limits<double>::quiet_NaN();
  bool has_heading = false;
  // Recall percentages at (0.25 m, 2 deg), (0.5 m, 5 deg), (5 m, 10 deg).
  double recall_025_2 = 0, recall_05_5 = 0, recall_5_10 = 0;
  // Particle filter figures (when a `converged` column is present).
  bool has_convergence = false;
  int updates_to_converge = -1;           // 1-based index of the first converged update; -1 never.
  bool converged_to_wrong_place = false;  // Some converged update was > wrong_place_m off.
  int wrong_place_updates = 0;
  // First 1-based update after which every error stays below settle_m; -1 if never.
  int updates_to_settle = -1;
};

// Matches estimates to the truth and computes the figures. Fails when no estimate matches.
Expected<EvaluationResult> Evaluate(const GroundTruth& truth,
                                    const std::vector<PoseEstimate>& estimates,
                                    const EvaluationOptions& options);

// The similarity x_world = scale * R * x_map + t from a map's frame to the scene's world frame.
// A localizer estimates poses in its map's frame; to score them against the simulator's truth the
// map frame is first aligned to the world through the map's aerial camera centres, whose true
// positions the scene knows. This is the standard evaluation alignment of SfM benchmarks: it
// removes the map's gauge (or its geo-registration error) and leaves the localizer's own error.
struct MapAlignment {
  double scale = 1.0;                               // Dimensionless.
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // Rotation world_from_map.
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // Translation, world metres.
  int num_images = 0;                               // Aerial images matched by name.
  double rms_m = 0.0;    // RMS distance of the aligned map centres to the true ones, metres.
  double yaw_rad = 0.0;  // Rotation of the map's x axis about world z, for headings.
};

// Estimates world_from_map by least squares (Umeyama) from map-frame camera centres of aerial
// images, matched by image name to the truth's aerial stills (a name may carry a directory).
// FailedPrecondition with fewer than 3 matches.
Expected<MapAlignment> AlignMapToTruth(
    const GroundTruth& truth,
    const std::vector<std::pair<std::string, Eigen::Vector3d>>& map_centres);

// Maps estimates from the map frame to the world frame: positions (z when present) and headings
// (rotated by the alignment's yaw).
void ApplyAlignment(const MapAlignment& alignment, std::vector<PoseEstimate>* estimates);

// Percentile p in [0, 100] of `values` with linear interpolation; NaN if empty.
double Percentile(std::vector<double> values, double p);

// The figures as JSON (an object) and as a short human-readable table.
std::string EvaluationToJson(const EvaluationResult& result);
std::string EvaluationToText(const EvaluationResult& result);

// A particle cloud for the plot: CSV `step,x_m,y_m[,weight]`.
struct Particle {
  int step = 0;
  double x_m = 0, y_m = 0, weight = 1.0;
};
Expected<std::vector<Particle>> ReadParticles(const std::string& path);
// ReadParticles() on text already read; `origin` names the file in errors.
Expected<std::vector<Particle>> ParseParticles(const std::string& text, const std::string& origin);

// Draws the truth path (green), the estimate (red; converged updates as filled dots) and, if given,
// the particles of the last step present in `particles` (blue) over the scene's truth orthophoto
// (grey canvas if missing). Returns a BGR image at most ~1600 pixels wide.
Expected<cv::Mat> DrawTrajectory(const GroundTruth& truth, const EvaluationResult& result,
                                 const std::vector<Particle>& particles);

// A self-contained HTML summary: figures table, error-per-update SVG chart, and an <img> of
// `plot_png_relative` (may be empty).
std::string EvaluationToHtml(const EvaluationResult& result, const std::string& title,
                             const std::string& plot_png_relative);

}  // namespace sim
}  // namespace helimap
