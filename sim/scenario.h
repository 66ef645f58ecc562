// Scenarios: where the cameras are. A helicopter survey (zig-zag "lawnmower" lines at a chosen
// altitude and overlap, nadir or slightly tilted, with smooth altitude and attitude jitter) sampled
// as stills and as video frames from one continuous trajectory, and a rover traverse (a smooth
// random path on the ground, a mast camera looking forward and down, noisy odometry with slips).
//
// Odometry model: the rover commands an increment u = (dx, dy, dheading) in the body frame of the
// previous step; wheels slip with probability p, then the true translation is (1 - slip) * u while
// the reported odometry is still u plus noise: reported ~ N(u, Q * |u|), Q = diag(q_x, q_y,
// q_heading) in m^2/m, m^2/m, rad^2/m and |u| the commanded distance in metres. So the variance of
// the error grows linearly with the distance travelled (a random walk in distance).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "base/status.h"
#include "sim/camera.h"
#include "sim/terrain.h"

namespace helimap {
namespace sim {

// One camera frame of a trajectory.
struct TimedPose {
  std::string name;  // Image file name ("000012.png") or empty for video frames.
  int index = 0;     // Frame number within its sequence.
  double time_s = 0;
  Pose cam_from_world;  // At the middle of the exposure.
  int line = -1;        // Flight line of the plan (0 = westmost) it was taken on; -1: a turn.
  // Sub-frame poses spread evenly over the exposure, oldest first, for motion blur (the middle one
  // is cam_from_world); empty when the exposure is instantaneous (SurveyOptions::motion_blur_px 0).
  std::vector<Pose> exposure;
};

struct SurveyOptions {
  double x0_m = 1.0, y0_m = 1.0;  // South-west corner of the area the camera centres cover.
  double x1_m = 5.0, y1_m = 5.0;  // North-east corner, metres.
  double altitude_m = 4.0;        // Nominal height above z = 0, metres.
  double forward_overlap = 0.8;   // Along-track footprint overlap of consecutive stills, [0, 0.95].
  double side_overlap = 0.7;      // Overlap of neighbouring lines, [0, 0.95].
  double speed_m_s = 1.0;         // Ground speed along the lines.
  double altitude_jitter_m = 0.15;  // Amplitude of smooth altitude variation, metres.
  double tilt_jitter_deg = 2.0;     // Amplitude of smooth roll/pitch variation, degrees.
  double yaw_jitter_deg = 3.0;      // Amplitude of smooth yaw variation, degrees.
  double forward_tilt_deg = 0.0;    // Constant tilt of the camera towards the direction of travel.
  double video_fps = 2.0;           // Video frame rate (0 = no video frames).
  uint64_t seed = 1;
  // Hard surveys, for the map builder's robustness matrix (docs/simulator.md); all off by default.
  int gap_first_line = 0;   // First flight line of the plan (0 = westmost) that is not flown ...
  int gap_lines = 0;        // ... and the number of consecutive lines left out (0 = no gap).
  int gap_first_still = 0;  // First still (index in the gap-free plan's flight order) not taken ...
  int gap_stills = 0;       // ... and the number of consecutive stills of its line left out.
  double oblique_roll_deg = 0.0;  // Camera roll on the oblique line, degrees, > 0 looks to the
                                  // right of the direction of travel (0 = no oblique line).
  int oblique_line = -1;          // Line of the plan flown oblique; -1 = the middle (lines / 2).
  // Camera motion during each exposure, in still-camera pixels at the nominal altitude (0 = sharp):
  // the exposure lasts motion_blur_px * altitude_m / (fy * speed_m_s) seconds, for stills and
  // video.
  double motion_blur_px = 0.0;
  Status Check() const;
};

struct Survey {
  std::vector<TimedPose> stills;  // Named 000000.png ... in flight order (renumbered over gaps).
  std::vector<TimedPose> video;   // Frames of the same flight at video_fps.
  int lines = 0;                  // Number of flight lines of the plan (including a gap's lines).
  int per_line = 0;               // Stills per line of the plan (before a still gap).
  double line_spacing_m = 0.0;    // East-west distance between neighbouring lines of the plan.
  double exposure_s = 0.0;        // Exposure time of every frame (motion blur; 0 = instantaneous).
  int oblique_line = -1;          // The line of the plan flown oblique, -1 when none.
};

// Plans the lawnmower survey for `camera` (used for the footprint). Lines run north-south
// (along y), alternating direction; image "up" points along the direction of travel. A line gap
// removes the lines from the flight (the helicopter crosses over to the next flown line, and the
// lines after the gap keep alternating); a still gap only skips the shutter (the flight and the
// video go on). Errors: a line gap that does not leave lines on both sides, a still gap that
// crosses the end of its line or lies in the line gap, an oblique line outside the plan or in the
// gap.
Expected<Survey> PlanSurvey(const SurveyOptions& options, const CameraModel& camera);

struct RoverOptions {
  int steps = 30;                 // Number of frames (step 0 is the start).
  double step_m = 0.2;            // Commanded distance per step, metres.
  double speed_m_s = 0.1;         // Driving speed (sets time_s).
  double x0_m = 1.0, y0_m = 1.0;  // The path stays inside this rectangle (south-west corner) ...
  double x1_m = 5.0, y1_m = 5.0;  // ... and north-east corner, metres.
  double start_x_m = -1, start_y_m = -1;  // Start position (negative: centre of the rectangle).
  double start_heading_rad = 1e9;         // Start heading (>= 1e9: random).
  double turn_sigma_rad = 0.04;    // Per-step change of the turn rate (curvature random walk).
  double camera_height_m = 1.2;    // Camera centre above the body origin (on the ground), m.
  double pitch_down_deg = 45.0;    // Camera pitch below the horizontal, degrees.
  double q_x = 4e-4;               // Odometry variance along body x per metre, m^2/m.
  double q_y = 4e-4;               // Odometry variance along body y per metre, m^2/m.
  double q_heading = 3e-4;         // Odometry heading variance per metre, rad^2/m.
  double slip_probability = 0.05;  // Chance per step that the wheels slip.
  double slip_min = 0.3;           // Slip fraction range (part of the commanded translation ...
  double slip_max = 0.8;           // ... that is lost).
  uint64_t seed = 1;
  Status Check() const;
};

// One step of the traverse.
struct RoverStep {
  int step = 0;
  double time_s = 0;
  double x_m = 0, y_m = 0, z_m = 0;  // Body origin on the ground, world frame.
  double heading_rad = 0;            // Angle of body x from world +x, CCW.
  double slip = 0;                   // Slip fraction of this step (0 = none).
  double odo_dx_m = 0, odo_dy_m = 0, odo_dheading_rad = 0;     // Reported increment from step-1.
  double true_dx_m = 0, true_dy_m = 0, true_dheading_rad = 0;  // True increment from step-1.
  double commanded_m = 0;  // |u|: commanded distance of this step.
  Pose cam_from_world;     // The mast camera's true pose.
  std::string name;        // "000012.png".
};

// Plans the traverse on `terrain` (body z follows the ground). Deterministic from options.seed.
Expected<std::vector<RoverStep>> PlanTraverse(const RoverOptions& options, const Terrain& terrain);

// The camera pose of a rover body at (x, y, z, heading) with the given mount.
Pose RoverCameraPose(double x_m, double y_m, double z_m, double heading_rad, double camera_height_m,
                     double pitch_down_deg);

}  // namespace sim
}  // namespace helimap
