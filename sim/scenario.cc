#include "sim/scenario.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "sim/noise.h"

namespace helimap {
namespace sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

std::string FrameName(int index) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06d.png", index);
  return buf;
}

double WrapAngle(double a) {
  a = std::fmod(a + kPi, 2.0 * kPi);
  if (a < 0) a += 2.0 * kPi;
  return a - kPi;
}

// A smooth deterministic signal of time in [-1, 1] with a correlation time of a few seconds.
double Smooth(double time_s, uint64_t seed, int channel) {
  return ValueNoise(time_s / 4.0, 13.0 * channel + 0.5, seed) * 0.7 +
         ValueNoise(time_s / 1.3, 7.0 * channel + 100.5, seed) * 0.3;
}

struct Waypoint {
  Eigen::Vector2d p;
  double arc_m;  // Arc length at this waypoint.
  double yaw;    // Direction of image "up" (CCW from +x) when arriving here.
};

// The lawnmower plan's geometry at the nominal altitude; image x is across track, y along track.
struct SurveyGrid {
  int lines = 0, per_line = 0;  // Lines of the plan, stills per line.
  double dx = 0, dy = 0;        // Line spacing, still spacing, metres.
};

SurveyGrid PlanGrid(const SurveyOptions& o, const CameraModel& camera) {
  const double across_m = o.altitude_m * camera.width / camera.fx;
  const double along_m = o.altitude_m * camera.height / camera.fy;
  const double line_spacing = std::max(1e-3, (1.0 - o.side_overlap) * across_m);
  const double still_spacing = std::max(1e-3, (1.0 - o.forward_overlap) * along_m);
  SurveyGrid g;
  g.lines = std::max(1, static_cast<int>(std::ceil((o.x1_m - o.x0_m) / line_spacing - 1e-9)) + 1);
  g.per_line =
      std::max(2, static_cast<int>(std::ceil((o.y1_m - o.y0_m) / still_spacing - 1e-9)) + 1);
  g.dx = g.lines > 1 ? (o.x1_m - o.x0_m) / (g.lines - 1) : 0.0;
  g.dy = (o.y1_m - o.y0_m) / (g.per_line - 1);
  return g;
}

bool InLineGap(const SurveyOptions& o, int line) {
  return o.gap_lines > 0 && line >= o.gap_first_line && line < o.gap_first_line + o.gap_lines;
}

// The hard-survey options that need the plan's size to be checked.
Status CheckAgainstGrid(const SurveyOptions& o, const SurveyGrid& g) {
  if (static_cast<long long>(g.lines) * g.per_line > 200000) {
    return Status::InvalidArgument(
        "survey: more than 200000 stills; raise altitude or lower overlap");
  }
  const std::string plan = " (the plan has " + std::to_string(g.lines) + " lines of " +
                           std::to_string(g.per_line) + " stills)";
  if (o.gap_lines > 0 && (o.gap_first_line < 1 || o.gap_first_line + o.gap_lines > g.lines - 1)) {
    return Status::InvalidArgument(
        "survey: gap_first_line/gap_lines must leave at least one line on each side" + plan);
  }
  if (o.gap_stills > 0) {
    const int line = o.gap_first_still / g.per_line;
    if (line >= g.lines || (o.gap_first_still + o.gap_stills - 1) / g.per_line != line) {
      return Status::InvalidArgument("survey: gap_first_still/gap_stills must lie within one line" +
                                     plan);
    }
    if (InLineGap(o, line)) {
      return Status::InvalidArgument("survey: the still gap lies in the line gap" + plan);
    }
  }
  if (o.oblique_roll_deg != 0.0) {
    const int line = o.oblique_line < 0 ? g.lines / 2 : o.oblique_line;
    if (line >= g.lines || InLineGap(o, line)) {
      return Status::InvalidArgument("survey: oblique_line " + std::to_string(line) +
                                     " is not a flown line" + plan);
    }
  }
  return Status::Ok();
}

// The continuous flight: a polyline over the flown lines and smooth attitude/altitude jitter.
class Flight {
 public:
  Flight(const SurveyOptions& o, const SurveyGrid& g) : o_(o), seed_(Hash3(o.seed, 0xA1, 0)) {
    // Flown line j runs north for even j and south for odd j; the lines of a gap are left out.
    double arc = 0.0;
    int flown = 0;
    line_start_.assign(g.lines, -1.0);
    line_end_.assign(g.lines, -1.0);
    for (int k = 0; k < g.lines; ++k) {
      if (InLineGap(o, k)) continue;
      const double x = g.lines > 1 ? o.x0_m + k * g.dx : 0.5 * (o.x0_m + o.x1_m);
      const bool north = (flown++ % 2) == 0;
      const Eigen::Vector2d a(x, north ? o.y0_m : o.y1_m), b(x, north ? o.y1_m : o.y0_m);
      const double yaw = north ? kPi / 2 : -kPi / 2;
      if (!wps_.empty()) arc += (a - wps_.back().p).norm();
      line_start_[k] = arc;
      wps_.push_back({a, arc, yaw});
      arc += (b - a).norm();
      line_end_[k] = arc;
      wps_.push_back({b, arc, yaw});
    }
    total_m_ = arc;
    oblique_line_ = o.oblique_roll_deg == 0.0 ? -1
                    : o.oblique_line < 0      ? g.lines / 2
                                              : o.oblique_line;
  }

  double total_m() const { return total_m_; }
  // Arc length where line k (of the plan) starts; -1 for a line of the gap.
  double LineStart(int k) const { return line_start_[k]; }
  int oblique_line() const { return oblique_line_; }

  // The line of the plan being flown at arc length s, or -1 in a turn.
  int LineAt(double s) const {
    for (size_t k = 0; k < line_start_.size(); ++k) {
      if (line_start_[k] >= 0.0 && s >= line_start_[k] && s <= line_end_[k]) {
        return static_cast<int>(k);
      }
    }
    return -1;
  }

  // The camera pose at arc length s, flying line `line` (-1 in a turn; selects the oblique roll).
  // Outside [0, total] the first and last lines are extended (sub-frames of an exposure).
  Pose At(double s, int line) const {
    size_t k = 1;
    while (k + 1 < wps_.size() && wps_[k].arc_m < s) ++k;
    const Waypoint& a = wps_[k - 1];
    const Waypoint& b = wps_[k];
    const double len = b.arc_m - a.arc_m;
    const double f = len > 0 ? (s - a.arc_m) / len : 0.0;
    const Eigen::Vector2d p = a.p + f * (b.p - a.p);
    double yaw = a.yaw;
    if (b.yaw != a.yaw) {
      // A connector between lines: turn through east (yaw 0) while crossing over.
      yaw = a.yaw + f * (b.yaw - a.yaw);
    }
    const double time = s / o_.speed_m_s;
    yaw += o_.yaw_jitter_deg * kDeg * Smooth(time, seed_, 0);
    const Eigen::Vector3d fwd(std::cos(yaw), std::sin(yaw), 0.0);
    const double tilt = o_.forward_tilt_deg * kDeg;
    const Eigen::Vector3d look =
        (-std::cos(tilt) * Eigen::Vector3d::UnitZ() + std::sin(tilt) * fwd);
    Eigen::Matrix3d r = LookRotation(look, fwd);
    double roll = o_.tilt_jitter_deg * kDeg * Smooth(time, seed_, 1);
    // A positive rotation about the direction of travel turns the optical axis to its left.
    if (line >= 0 && line == oblique_line_) roll -= o_.oblique_roll_deg * kDeg;
    const double pitch = o_.tilt_jitter_deg * kDeg * Smooth(time, seed_, 2);
    const Eigen::Vector3d side = Eigen::Vector3d::UnitZ().cross(fwd);
    r = (Eigen::AngleAxisd(roll, fwd) * Eigen::AngleAxisd(pitch, side)).toRotationMatrix() * r;
    const double alt = o_.altitude_m + o_.altitude_jitter_m * Smooth(time, seed_, 3);
    return Pose::FromCentreAndRotation(Eigen::Vector3d(p.x(), p.y(), alt), r);
  }

  // A frame at arc length s on `line`: its pose (s clamped to the flight) and, when the exposure
  // moves the camera by exposure_m, its sub-frame poses, about 0.5 still pixels apart.
  TimedPose Frame(double s, int line, double exposure_m, double blur_px) const {
    TimedPose tp;
    tp.line = line;
    tp.cam_from_world = At(std::clamp(s, 0.0, total_m_), line);
    if (exposure_m > 0.0) {
      const int n = 2 * static_cast<int>(std::ceil(blur_px)) + 1;
      for (int i = 0; i < n; ++i) {
        const double u = static_cast<double>(i) / (n - 1) - 0.5;
        tp.exposure.push_back(i == n / 2 ? tp.cam_from_world : At(s + u * exposure_m, line));
      }
    }
    return tp;
  }

 private:
  const SurveyOptions& o_;
  uint64_t seed_;
  std::vector<Waypoint> wps_;
  std::vector<double> line_start_, line_end_;  // Arc lengths; -1 for a line of the gap.
  double total_m_ = 0.0;
  int oblique_line_ = -1;
};

}  // namespace

Status SurveyOptions::Check() const {
  if (!(x1_m > x0_m) || !(y1_m > y0_m)) {
    return Status::InvalidArgument("survey: need x1_m > x0_m and y1_m > y0_m");
  }
  if (!(altitude_m > 0.3) || altitude_m > 1000.0) {
    return Status::InvalidArgument("survey: altitude_m must be in (0.3, 1000]");
  }
  if (forward_overlap < 0.0 || forward_overlap > 0.95 || side_overlap < 0.0 ||
      side_overlap > 0.95) {
    return Status::InvalidArgument("survey: overlaps must be in [0, 0.95]");
  }
  if (!(speed_m_s > 0.0)) return Status::InvalidArgument("survey: speed_m_s must be > 0");
  if (altitude_jitter_m < 0.0 || altitude_jitter_m > 0.5 * altitude_m) {
    return Status::InvalidArgument("survey: altitude_jitter_m must be in [0, altitude_m/2]");
  }
  if (tilt_jitter_deg < 0.0 || tilt_jitter_deg > 30.0 || yaw_jitter_deg < 0.0 ||
      yaw_jitter_deg > 90.0) {
    return Status::InvalidArgument("survey: tilt_jitter_deg in [0,30], yaw_jitter_deg in [0,90]");
  }
  if (forward_tilt_deg < -45.0 || forward_tilt_deg > 45.0) {
    return Status::InvalidArgument("survey: forward_tilt_deg must be in [-45, 45]");
  }
  if (video_fps < 0.0 || video_fps > 120.0) {
    return Status::InvalidArgument("survey: video_fps must be in [0, 120]");
  }
  if (gap_lines < 0 || gap_first_line < 0) {
    return Status::InvalidArgument("survey: gap_first_line and gap_lines must be >= 0");
  }
  if (gap_stills < 0 || gap_first_still < 0) {
    return Status::InvalidArgument("survey: gap_first_still and gap_stills must be >= 0");
  }
  if (!(std::abs(oblique_roll_deg) <= 60.0)) {
    return Status::InvalidArgument("survey: oblique_roll_deg must be in [-60, 60]");
  }
  if (oblique_line < -1) return Status::InvalidArgument("survey: oblique_line must be >= -1");
  if (!(motion_blur_px >= 0.0) || motion_blur_px > 64.0) {
    return Status::InvalidArgument("survey: motion_blur_px must be in [0, 64]");
  }
  return Status::Ok();
}

Expected<Survey> PlanSurvey(const SurveyOptions& o, const CameraModel& camera) {
  HELIMAP_RETURN_IF_ERROR(o.Check());
  HELIMAP_RETURN_IF_ERROR(camera.Check());
  const SurveyGrid g = PlanGrid(o, camera);
  HELIMAP_RETURN_IF_ERROR(CheckAgainstGrid(o, g));
  const Flight flight(o, g);
  // The ground distance flown during one exposure: motion_blur_px still pixels at the altitude.
  const double exposure_m = o.motion_blur_px * o.altitude_m / camera.fy;

  Survey survey;
  survey.lines = g.lines;
  survey.per_line = g.per_line;
  survey.line_spacing_m = g.dx;
  survey.exposure_s = exposure_m / o.speed_m_s;
  survey.oblique_line = flight.oblique_line();
  for (int k = 0; k < g.lines; ++k) {
    if (InLineGap(o, k)) continue;
    const double line_start = flight.LineStart(k);
    for (int m = 0; m < g.per_line; ++m) {
      const int planned = k * g.per_line + m;
      if (o.gap_stills > 0 && planned >= o.gap_first_still &&
          planned < o.gap_first_still + o.gap_stills) {
        continue;
      }
      const double s = line_start + m * g.dy;
      TimedPose tp = flight.Frame(s, k, exposure_m, o.motion_blur_px);
      tp.index = static_cast<int>(survey.stills.size());
      tp.name = FrameName(tp.index);
      tp.time_s = s / o.speed_m_s;
      survey.stills.push_back(std::move(tp));
    }
  }
  if (o.video_fps > 0.0) {
    const double step_m = o.speed_m_s / o.video_fps;
    const int frames = static_cast<int>(std::floor(flight.total_m() / step_m + 1e-9)) + 1;
    for (int f = 0; f < frames; ++f) {
      const double s = f * step_m;
      TimedPose tp = flight.Frame(s, flight.LineAt(s), exposure_m, o.motion_blur_px);
      tp.index = f;
      tp.time_s = f / o.video_fps;
      survey.video.push_back(std::move(tp));
    }
  }
  return survey;
}

Status RoverOptions::Check() const {
  if (steps < 1 || steps > 1000000) return Status::InvalidArgument("rover: steps in [1, 1e6]");
  if (!(step_m > 0.0) || step_m > 10.0) return Status::InvalidArgument("rover: step_m in (0, 10]");
  if (!(speed_m_s > 0.0)) return Status::InvalidArgument("rover: speed_m_s must be > 0");
  if (!(x1_m > x0_m) || !(y1_m > y0_m)) {
    return Status::InvalidArgument("rover: need x1_m > x0_m and y1_m > y0_m");
  }
  if (!(camera_height_m >= 0.1) || camera_height_m > 5.0) {
    return Status::InvalidArgument("rover: camera_height_m in [0.1, 5]");
  }
  if (pitch_down_deg < 0.0 || pitch_down_deg > 89.0) {
    return Status::InvalidArgument("rover: pitch_down_deg in [0, 89]");
  }
  if (q_x < 0.0 || q_y < 0.0 || q_heading < 0.0) {
    return Status::InvalidArgument("rover: odometry variances q_* must be >= 0");
  }
  if (slip_probability < 0.0 || slip_probability > 1.0) {
    return Status::InvalidArgument("rover: slip_probability in [0, 1]");
  }
  if (slip_min < 0.0 || slip_max > 1.0 || slip_min > slip_max) {
    return Status::InvalidArgument("rover: need 0 <= slip_min <= slip_max <= 1");
  }
  if (turn_sigma_rad < 0.0) return Status::InvalidArgument("rover: turn_sigma_rad must be >= 0");
  return Status::Ok();
}

Pose RoverCameraPose(double x, double y, double z, double heading, double camera_height_m,
                     double pitch_down_deg) {
  const Eigen::Vector3d fwd(std::cos(heading), std::sin(heading), 0.0);
  const double p = pitch_down_deg * kDeg;
  const Eigen::Vector3d look = std::cos(p) * fwd - std::sin(p) * Eigen::Vector3d::UnitZ();
  return Pose::FromCentreAndRotation(Eigen::Vector3d(x, y, z + camera_height_m),
                                     LookRotation(look, Eigen::Vector3d::UnitZ()));
}

Expected<std::vector<RoverStep>> PlanTraverse(const RoverOptions& o, const Terrain& terrain) {
  HELIMAP_RETURN_IF_ERROR(o.Check());
  Rng rng(o.seed, 0xB2);
  Rng noise(o.seed, 0xB3);
  // Body height: mean ground height under the body and its four wheels (0.3 m out), so that the
  // rover rides over small rocks instead of jumping onto them.
  auto ground_z = [&](double x, double y, double heading) {
    const double c = std::cos(heading), s = std::sin(heading);
    double sum = terrain.HeightAt(x, y);
    for (const auto& w : {std::make_pair(0.3, 0.25), std::make_pair(0.3, -0.25),
                          std::make_pair(-0.3, 0.25), std::make_pair(-0.3, -0.25)}) {
      sum += terrain.HeightAt(x + c * w.first - s * w.second, y + s * w.first + c * w.second);
    }
    return sum / 5.0;
  };
  const double cxm = 0.5 * (o.x0_m + o.x1_m), cym = 0.5 * (o.y0_m + o.y1_m);
  double x = o.start_x_m >= 0 ? o.start_x_m : cxm;
  double y = o.start_y_m >= 0 ? o.start_y_m : cym;
  double heading = o.start_heading_rad < 1e9 ? o.start_heading_rad : rng.Uniform(-kPi, kPi);
  double turn_rate = 0.0;  // rad per step
  const double margin = std::min({0.8, 0.25 * (o.x1_m - o.x0_m), 0.25 * (o.y1_m - o.y0_m)});
  std::vector<RoverStep> steps;
  steps.reserve(o.steps);
  double time = 0.0;
  for (int k = 0; k < o.steps; ++k) {
    RoverStep st;
    st.step = k;
    if (k > 0) {
      // Steer: random-walk turn rate, pulled back towards the centre near the edges.
      turn_rate = 0.85 * turn_rate + o.turn_sigma_rad * rng.Normal();
      const double lookahead = 3.0 * o.step_m;
      const double nxp = x + lookahead * std::cos(heading), nyp = y + lookahead * std::sin(heading);
      if (nxp < o.x0_m + margin || nxp > o.x1_m - margin || nyp < o.y0_m + margin ||
          nyp > o.y1_m - margin) {
        const double to_centre = std::atan2(cym - y, cxm - x);
        turn_rate = std::clamp(WrapAngle(to_centre - heading), -0.2, 0.2);
      }
      turn_rate = std::clamp(turn_rate, -0.2, 0.2);
      const double dh = turn_rate;
      const double cmd_dx = o.step_m * std::cos(0.5 * dh), cmd_dy = o.step_m * std::sin(0.5 * dh);
      st.slip = rng.Uniform() < o.slip_probability ? rng.Uniform(o.slip_min, o.slip_max) : 0.0;
      st.true_dx_m = (1.0 - st.slip) * cmd_dx;
      st.true_dy_m = (1.0 - st.slip) * cmd_dy;
      st.true_dheading_rad = dh;
      st.commanded_m = o.step_m;
      st.odo_dx_m = cmd_dx + std::sqrt(o.q_x * o.step_m) * noise.Normal();
      st.odo_dy_m = cmd_dy + std::sqrt(o.q_y * o.step_m) * noise.Normal();
      st.odo_dheading_rad = dh + std::sqrt(o.q_heading * o.step_m) * noise.Normal();
      const double c = std::cos(heading), s = std::sin(heading);
      x += c * st.true_dx_m - s * st.true_dy_m;
      y += s * st.true_dx_m + c * st.true_dy_m;
      heading = WrapAngle(heading + dh);
      time += o.step_m / o.speed_m_s;
    }
    st.time_s = time;
    st.x_m = x;
    st.y_m = y;
    st.z_m = ground_z(x, y, heading);
    st.heading_rad = heading;
    st.cam_from_world = RoverCameraPose(x, y, st.z_m, heading, o.camera_height_m, o.pitch_down_deg);
    st.name = FrameName(k);
    steps.push_back(st);
  }
  return steps;
}

}  // namespace sim
}  // namespace helimap
