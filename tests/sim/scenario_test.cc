// Survey planning (overlap, counts), rover traverse and the odometry noise model N(u, Q |u|).
#include "sim/scenario.h"

#include <gtest/gtest.h>

#include <cmath>

#include "sim/scene.h"

namespace helimap::sim {
namespace {

Terrain FlatTerrain(double extent_m) {
  Terrain::Options o;
  o.type = TerrainType::kPoor;
  o.width_m = o.height_m = extent_m;
  o.cell_m = 0.05;
  o.relief_m = 0.0;
  o.rock_density_scale = 0.0;
  o.crater_density_scale = 0.0;
  auto t = Terrain::Generate(o);
  EXPECT_TRUE(t.ok());
  return std::move(t).value();
}

TEST(SimScenario, SmallPresetSurveyHasSolidOverlapAndCiSize) {
  auto o = SceneOptions::FromPreset("small", TerrainType::kRich, 3);
  ASSERT_TRUE(o.ok()) << o.status().ToString();
  auto survey = PlanSurvey(o->survey, o->aerial_camera);
  ASSERT_TRUE(survey.ok());
  const size_t n = survey->stills.size();
  EXPECT_GE(n, 20u);
  EXPECT_LE(n, 40u);
  EXPECT_GE(survey->lines, 3);
  const CameraModel& cam = o->aerial_camera;
  const int per_line = static_cast<int>(n) / survey->lines;
  // Along-track overlap between consecutive stills of a line, and across-track overlap between
  // lines, from the true centres and the nominal altitude footprint.
  for (int l = 0; l < survey->lines; ++l) {
    for (int k = 1; k < per_line; ++k) {
      const Eigen::Vector3d a = survey->stills[l * per_line + k - 1].cam_from_world.Centre();
      const Eigen::Vector3d b = survey->stills[l * per_line + k].cam_from_world.Centre();
      const double along = std::min(a.z(), b.z()) * cam.height / cam.fy;
      EXPECT_GE(1.0 - std::abs(b.y() - a.y()) / along, 0.7);
      EXPECT_NEAR(a.z(), o->survey.altitude_m, o->survey.altitude_jitter_m + 1e-9);
      // Nadir within the jitter: the optical axis is within a few degrees of straight down.
      EXPECT_LT(
          std::acos(-survey->stills[l * per_line + k].cam_from_world.Axis(2).z()) * 180 / M_PI,
          2.0 * o->survey.tilt_jitter_deg + 0.1);
    }
    if (l > 0) {
      const double dx = std::abs(survey->stills[l * per_line].cam_from_world.Centre().x() -
                                 survey->stills[(l - 1) * per_line].cam_from_world.Centre().x());
      const double across =
          (o->survey.altitude_m - o->survey.altitude_jitter_m) * cam.width / cam.fx;
      EXPECT_GE(1.0 - dx / across, 0.6);
    }
  }
  // Video frames follow the same flight, in time order.
  ASSERT_GT(survey->video.size(), 5u);
  for (size_t k = 1; k < survey->video.size(); ++k) {
    EXPECT_GT(survey->video[k].time_s, survey->video[k - 1].time_s);
  }
  SurveyOptions bad = o->survey;
  bad.forward_overlap = 0.99;
  EXPECT_FALSE(PlanSurvey(bad, cam).ok());
}

TEST(SimScenario, OdometryNoiseMatchesQ) {
  const Terrain terrain = FlatTerrain(40.0);
  RoverOptions o;
  o.steps = 20000;
  o.step_m = 0.25;
  o.x0_m = o.y0_m = 2.0;
  o.x1_m = o.y1_m = 38.0;
  o.q_x = 9e-4;
  o.q_y = 4e-4;
  o.q_heading = 2.5e-4;
  o.slip_probability = 0.1;
  auto steps = PlanTraverse(o, terrain);
  ASSERT_TRUE(steps.ok());
  double sx = 0, sy = 0, sh = 0, mean_x = 0;
  int n = 0, slips = 0;
  for (const RoverStep& s : *steps) {
    if (s.step == 0) continue;
    if (s.slip > 0) {
      ++slips;
      EXPECT_LT(std::hypot(s.true_dx_m, s.true_dy_m), (1.0 - o.slip_min) * o.step_m + 1e-9);
      continue;
    }
    // Without slip the commanded increment is the true one, so the error is the pure noise.
    const double ex = s.odo_dx_m - s.true_dx_m, ey = s.odo_dy_m - s.true_dy_m;
    const double eh = s.odo_dheading_rad - s.true_dheading_rad;
    sx += ex * ex;
    sy += ey * ey;
    sh += eh * eh;
    mean_x += ex;
    ++n;
  }
  ASSERT_GT(n, 15000);
  // Variance per metre: var / |u| should equal q within a few percent (n ~ 18000 -> ~2% s.e.).
  EXPECT_NEAR(sx / n / o.step_m, o.q_x, 0.07 * o.q_x);
  EXPECT_NEAR(sy / n / o.step_m, o.q_y, 0.07 * o.q_y);
  EXPECT_NEAR(sh / n / o.step_m, o.q_heading, 0.07 * o.q_heading);
  EXPECT_NEAR(mean_x / n, 0.0, 4.0 * std::sqrt(o.q_x * o.step_m / n));
  EXPECT_NEAR(static_cast<double>(slips) / (o.steps - 1), o.slip_probability, 0.01);
  // The path stays inside its rectangle (with the steering margin).
  for (const RoverStep& s : *steps) {
    EXPECT_GT(s.x_m, o.x0_m - 0.5);
    EXPECT_LT(s.x_m, o.x1_m + 0.5);
  }
}

TEST(SimScenario, NoiseGrowsWithDistanceTravelled) {
  // Twice the step length -> twice the variance per step (N(u, Q |u|)).
  const Terrain terrain = FlatTerrain(30.0);
  double var[2];
  for (int k = 0; k < 2; ++k) {
    RoverOptions o;
    o.steps = 8000;
    o.step_m = k == 0 ? 0.1 : 0.2;
    o.x0_m = o.y0_m = 2;
    o.x1_m = o.y1_m = 28;
    o.slip_probability = 0;
    auto steps = PlanTraverse(o, terrain);
    ASSERT_TRUE(steps.ok());
    double s = 0;
    for (const RoverStep& st : *steps) s += std::pow(st.odo_dx_m - st.true_dx_m, 2);
    var[k] = s / (o.steps - 1);
  }
  EXPECT_NEAR(var[1] / var[0], 2.0, 0.2);
}

TEST(SimScenario, RoverCameraLooksForwardAndDown) {
  const Pose p = RoverCameraPose(1.0, 2.0, 0.1, M_PI / 2, 1.3, 40.0);
  EXPECT_NEAR((p.Centre() - Eigen::Vector3d(1.0, 2.0, 1.4)).norm(), 0.0, 1e-12);
  const Eigen::Vector3d z = p.Axis(2);
  EXPECT_NEAR(z.x(), 0.0, 1e-12);
  EXPECT_NEAR(std::atan2(-z.z(), z.y()) * 180 / M_PI, 40.0, 1e-9);
  EXPECT_NEAR(p.Axis(0).x(), 1.0, 1e-12);  // Heading north: image x points east (rover's right).
  RoverOptions bad;
  bad.pitch_down_deg = 95;
  EXPECT_FALSE(bad.Check().ok());
}

}  // namespace
}  // namespace helimap::sim
