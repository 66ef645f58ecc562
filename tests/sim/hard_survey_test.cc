// Hard surveys for the map builder's robustness matrix (issue 13): gaps in the lawnmower, motion
// blur, exposure jitter, an oblique leg, and poor terrain at 60 % forward overlap.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "base/file_util.h"
#include "sim/scenario.h"
#include "sim/scene.h"

namespace helimap::sim {
namespace {

namespace fs = std::filesystem;

constexpr double kRadToDeg = 180.0 / M_PI;

SceneOptions Small(TerrainType type = TerrainType::kRich, uint64_t seed = 5) {
  auto o = SceneOptions::FromPreset("small", type, seed);
  EXPECT_TRUE(o.ok()) << o.status().ToString();
  return *o;
}

// The small preset with 192x144 frames, for tests that render.
SceneOptions Tiny(uint64_t seed = 5) {
  SceneOptions o = Small(TerrainType::kRich, seed);
  o.aerial_camera = o.aerial_camera.Scaled(0.375);
  o.rover_camera = o.rover_camera.Scaled(0.375);
  o.rover.steps = 2;
  return o;
}

// East-west extent [min, max] of a still's footprint on the plane z = 0 (image corners).
std::pair<double, double> FootprintX(const CameraModel& cam, const Pose& pose) {
  double lo = 1e9, hi = -1e9;
  const Eigen::Vector3d c = pose.Centre();
  for (const Eigen::Vector2d& px :
       {Eigen::Vector2d(0, 0), Eigen::Vector2d(cam.width, 0), Eigen::Vector2d(0, cam.height),
        Eigen::Vector2d(cam.width, cam.height)}) {
    const Eigen::Vector3d d = pose.q.conjugate() * cam.UnprojectToRay(px);
    const Eigen::Vector3d g = c + (-c.z() / d.z()) * d;
    lo = std::min(lo, g.x());
    hi = std::max(hi, g.x());
  }
  return {lo, hi};
}

// Roll of the optical axis to the right of the direction of travel (image up), degrees.
double RollRightDeg(const Pose& pose) {
  const Eigen::Vector3d look = pose.Axis(2);
  Eigen::Vector3d fwd = -pose.Axis(1);  // Image up.
  fwd.z() = 0.0;
  const Eigen::Vector3d right = fwd.normalized().cross(Eigen::Vector3d::UnitZ());
  return std::atan2(look.dot(right), -look.z()) * kRadToDeg;
}

cv::Mat Gray64(const cv::Mat& bgr) {
  cv::Mat g, d;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  g.convertTo(d, CV_64F);
  return d;
}

// Spectral energy of a Hann-windowed grey image at high frequency along image y (|f_y| in [0.15,
// 0.5] cycles/pixel, |f_x| < 0.04) or, for along_y false, the same band along image x. A blur
// along y attenuates the first band by its kernel's transfer function and leaves the second alone.
double HighFrequencyEnergy(const cv::Mat& gray, bool along_y) {
  cv::Mat windowed(gray.size(), CV_64F);
  for (int r = 0; r < gray.rows; ++r) {
    for (int c = 0; c < gray.cols; ++c) {
      const double w = (0.5 - 0.5 * std::cos(2 * M_PI * (r + 0.5) / gray.rows)) *
                       (0.5 - 0.5 * std::cos(2 * M_PI * (c + 0.5) / gray.cols));
      windowed.at<double>(r, c) = w * gray.at<double>(r, c);
    }
  }
  cv::Mat spectrum;
  cv::dft(windowed, spectrum, cv::DFT_COMPLEX_OUTPUT);
  double e = 0.0;
  for (int r = 0; r < spectrum.rows; ++r) {
    const double fy = std::abs((r <= spectrum.rows / 2 ? r : r - spectrum.rows) /
                               static_cast<double>(spectrum.rows));
    for (int c = 0; c < spectrum.cols; ++c) {
      const double fx = std::abs((c <= spectrum.cols / 2 ? c : c - spectrum.cols) /
                                 static_cast<double>(spectrum.cols));
      const double high = along_y ? fy : fx, low = along_y ? fx : fy;
      if (high < 0.15 || low >= 0.04) continue;
      const cv::Vec2d z = spectrum.at<cv::Vec2d>(r, c);
      e += z[0] * z[0] + z[1] * z[1];
    }
  }
  return e;
}

// Mean of the linearised (gamma 2.2 undone) grey level.
double LinearMean(const cv::Mat& bgr) {
  const cv::Mat g = Gray64(bgr);
  double sum = 0.0;
  for (int r = 0; r < g.rows; ++r) {
    for (int c = 0; c < g.cols; ++c) sum += std::pow(g.at<double>(r, c) / 255.0, 2.2);
  }
  return sum / static_cast<double>(g.total());
}

std::string TempDir(const std::string& name) {
  const std::string d =
      (fs::temp_directory_path() / ("helimap_hard_" + name + "_" + std::to_string(getpid())))
          .string();
  fs::remove_all(d);
  return d;
}

std::map<std::string, std::string> ReadTree(const std::string& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    files[fs::relative(e.path(), dir).string()] = *ReadFileToString(e.path().string());
  }
  return files;
}

TEST(SimHardSurvey, DefaultsPassCheck) {
  EXPECT_TRUE(SurveyOptions().Check().ok());
  SurveyOptions bad;
  bad.gap_lines = -1;
  EXPECT_NE(bad.Check().message().find("gap_lines"), std::string::npos);
  bad = SurveyOptions();
  bad.motion_blur_px = -1;
  EXPECT_NE(bad.Check().message().find("motion_blur_px"), std::string::npos);
  bad = SurveyOptions();
  bad.oblique_roll_deg = 70;
  EXPECT_NE(bad.Check().message().find("oblique_roll_deg"), std::string::npos);
  SceneOptions scene = Small();
  scene.aerial_exposure_jitter = 1.0;
  EXPECT_NE(scene.Check().message().find("aerial_exposure_jitter"), std::string::npos);
}

// Skipping lines splits the survey into two blocks; at 70 % side overlap, lines 3 spacings apart
// (2 skipped) overlap by 1 - 3 * 0.3 = 10 %, 4 spacings apart (3 skipped) not at all.
TEST(SimHardSurvey, LineGapLeavesTwoBlocksWithTheExpectedOverlap) {
  SceneOptions o = Small();
  const CameraModel& cam = o.aerial_camera;
  SurveyOptions s = o.survey;
  s.altitude_jitter_m = s.tilt_jitter_deg = s.yaw_jitter_deg = 0.0;  // Exact footprints.
  const double across = s.altitude_m * cam.width / cam.fx;
  s.x1_m = s.x0_m + 7 * (1.0 - s.side_overlap) * across;  // 8 lines, exactly 70 % side overlap.
  auto full = PlanSurvey(s, cam);
  ASSERT_TRUE(full.ok()) << full.status().ToString();
  ASSERT_EQ(full->lines, 8);
  for (int skipped : {2, 3}) {
    SurveyOptions g = s;
    g.gap_first_line = 3;
    g.gap_lines = skipped;
    auto survey = PlanSurvey(g, cam);
    ASSERT_TRUE(survey.ok()) << survey.status().ToString();
    EXPECT_EQ(survey->stills.size(), static_cast<size_t>((8 - skipped) * full->per_line));
    // No still in the gap's strip (the skipped lines +- half a spacing).
    const double strip_lo = s.x0_m + (3 - 0.5) * survey->line_spacing_m;
    const double strip_hi = s.x0_m + (3 + skipped - 0.5) * survey->line_spacing_m;
    double west_edge_of_east_block = 1e9, east_edge_of_west_block = -1e9;
    for (size_t k = 0; k < survey->stills.size(); ++k) {
      const TimedPose& tp = survey->stills[k];
      EXPECT_EQ(tp.index, static_cast<int>(k));  // Renumbered over the gap.
      const double x = tp.cam_from_world.Centre().x();
      EXPECT_FALSE(x > strip_lo && x < strip_hi) << tp.name << " at x " << x;
      EXPECT_FALSE(tp.line >= 3 && tp.line < 3 + skipped);
      const auto [lo, hi] = FootprintX(cam, tp.cam_from_world);
      if (tp.line < 3) east_edge_of_west_block = std::max(east_edge_of_west_block, hi);
      if (tp.line >= 3 + skipped) west_edge_of_east_block = std::min(west_edge_of_east_block, lo);
    }
    const double overlap = (east_edge_of_west_block - west_edge_of_east_block) / across;
    if (skipped == 2) {
      EXPECT_NEAR(overlap, 0.1, 0.005);
    } else {
      EXPECT_LE(overlap, 0.0);
    }
    // The flight crosses over the gap: the first line after it starts where the last line before
    // it ended (the lines keep alternating), one turn later.
    const auto last_west = std::find_if(survey->stills.rbegin(), survey->stills.rend(),
                                        [](const TimedPose& tp) { return tp.line == 2; });
    const auto first_east =
        std::find_if(survey->stills.begin(), survey->stills.end(),
                     [&](const TimedPose& tp) { return tp.line == 3 + skipped; });
    EXPECT_NEAR(last_west->cam_from_world.Centre().y(), first_east->cam_from_world.Centre().y(),
                1e-9);
    EXPECT_GT(first_east->time_s, last_west->time_s);
  }
  // The small preset's 4 lines: a 2-line gap from line 1 leaves lines 0 and 3, ~10 % overlap.
  SurveyOptions small = o.survey;
  small.gap_first_line = 1;
  small.gap_lines = 2;
  auto two_blocks = PlanSurvey(small, cam);
  ASSERT_TRUE(two_blocks.ok()) << two_blocks.status().ToString();
  EXPECT_EQ(two_blocks->stills.size(), 2u * two_blocks->per_line);
  // A gap must leave lines on both sides.
  small.gap_first_line = 0;
  EXPECT_FALSE(PlanSurvey(small, cam).ok());
  small.gap_first_line = 2;
  EXPECT_NE(PlanSurvey(small, cam).status().message().find("each side"), std::string::npos);
}

TEST(SimHardSurvey, StillGapSkipsARunAlongOneLine) {
  SceneOptions o = Small();
  auto full = PlanSurvey(o.survey, o.aerial_camera);
  ASSERT_TRUE(full.ok());
  const int per_line = full->per_line;
  SurveyOptions s = o.survey;
  s.gap_first_still = per_line + 2;  // Stills 2, 3, 4 of line 1.
  s.gap_stills = 3;
  auto survey = PlanSurvey(s, o.aerial_camera);
  ASSERT_TRUE(survey.ok()) << survey.status().ToString();
  ASSERT_EQ(survey->stills.size(), full->stills.size() - 3);
  std::vector<double> line1_y;
  for (size_t k = 0; k < survey->stills.size(); ++k) {
    EXPECT_EQ(survey->stills[k].index, static_cast<int>(k));  // Renumbered, names contiguous.
    if (survey->stills[k].line == 1)
      line1_y.push_back(survey->stills[k].cam_from_world.Centre().y());
  }
  ASSERT_EQ(line1_y.size(), static_cast<size_t>(per_line - 3));
  const double dy = (s.y1_m - s.y0_m) / (per_line - 1);
  // Line 1 flies south: a jump of 4 spacings between its 2nd and 3rd remaining stills.
  EXPECT_NEAR(line1_y[1] - line1_y[2], 4 * dy, 1e-9);
  EXPECT_NEAR(line1_y[0] - line1_y[1], dy, 1e-9);
  // The other stills are those of the full plan; the flight (and its video) is unchanged.
  EXPECT_EQ(survey->stills[per_line + 2].time_s, full->stills[per_line + 5].time_s);
  EXPECT_EQ(survey->video.size(), full->video.size());
  // The run must stay within one line.
  s.gap_first_still = 2 * per_line - 1;
  EXPECT_NE(PlanSurvey(s, o.aerial_camera).status().message().find("within one line"),
            std::string::npos);
}

TEST(SimHardSurvey, MotionBlurSmearsAlongTrackOnly) {
  SceneOptions sharp = Tiny();
  sharp.render.noise_sigma_dn = 0.0;  // Energy of the texture, not of the sensor noise.
  sharp.survey.video_fps = 0.0;
  SceneOptions blurred = sharp;
  blurred.survey.motion_blur_px = 4.0;
  auto a = BuildScene(sharp);
  auto b = BuildScene(blurred);
  ASSERT_TRUE(a.ok() && b.ok());
  const int per_line = a->survey.per_line;
  // The same poses at mid-exposure; 9 sub-frames 0.5 px apart.
  ASSERT_EQ(b->survey.stills[3].exposure.size(), 9u);
  EXPECT_NEAR(b->survey.exposure_s,
              4.0 * sharp.survey.altitude_m / sharp.aerial_camera.fy / sharp.survey.speed_m_s,
              1e-12);
  // One still on a north-going and one on a south-going line; image y is along track on both.
  for (int k : {3, per_line + 3}) {
    const TimedPose& ta = a->survey.stills[k];
    const TimedPose& tb = b->survey.stills[k];
    EXPECT_EQ(ta.cam_from_world.t, tb.cam_from_world.t);
    // The sub-frames move the camera by 4 pixels' worth of ground along the direction of travel.
    const Eigen::Vector3d travel = tb.exposure.back().Centre() - tb.exposure.front().Centre();
    EXPECT_NEAR(travel.norm(), 4.0 * sharp.survey.altitude_m / sharp.aerial_camera.fy, 1e-3);
    EXPECT_NEAR(std::abs(travel.normalized().dot(-ta.cam_from_world.Axis(1))), 1.0, 0.01);
    const cv::Mat ga = Gray64(RenderSurveyFrame(*a, ta, AerialSequence::kStills).image);
    const cv::Mat gb = Gray64(RenderSurveyFrame(*b, tb, AerialSequence::kStills).image);
    const double along = HighFrequencyEnergy(gb, true) / HighFrequencyEnergy(ga, true);
    const double across = HighFrequencyEnergy(gb, false) / HighFrequencyEnergy(ga, false);
    std::printf("still %d: high-frequency energy along track x%.2f, across track x%.2f\n", k, along,
                across);
    // Measured 0.03-0.05 along and ~0.8 across (the sub-frames also remove the sharp render's
    // aliasing, which point sampling folds into every band).
    EXPECT_LT(along, 0.2);
    EXPECT_GT(across, 0.65);
    EXPECT_GT(across, 5.0 * along);
  }
}

TEST(SimHardSurvey, ExposureJitterChangesFrameBrightnessDeterministically) {
  const double f = 0.3;
  // The draws: uniform in [1 - F, 1 + F], a small gamma change.
  double sum = 0.0, sq = 0.0;
  for (int k = 0; k < 4000; ++k) {
    const ExposureChange e = DrawExposureChange(f, static_cast<uint64_t>(k) * 7919);
    ASSERT_GE(e.gain, 1.0 - f);
    ASSERT_LE(e.gain, 1.0 + f);
    ASSERT_LE(std::abs(e.gamma_power - 1.0), 0.1 * f + 1e-12);
    sum += e.gain;
    sq += (e.gain - 1.0) * (e.gain - 1.0);
  }
  EXPECT_NEAR(sum / 4000, 1.0, 0.01);
  EXPECT_NEAR(std::sqrt(sq / 4000), f / std::sqrt(3.0), 0.01);
  EXPECT_EQ(DrawExposureChange(0.0, 3).gain, 1.0);

  SceneOptions plain = Tiny();
  plain.render.noise_sigma_dn = 0.0;
  plain.survey.video_fps = 0.0;
  SceneOptions jittered = plain;
  jittered.aerial_exposure_jitter = f;
  auto a = BuildScene(plain);
  auto b = BuildScene(jittered);
  ASSERT_TRUE(a.ok() && b.ok());
  const TimedPose still = a->survey.stills[4];
  const double reference = LinearMean(RenderSurveyFrame(*a, still, AerialSequence::kStills).image);
  // The same view as 12 different frames: the linear mean follows each frame's gain.
  double lo = 1e9, hi = -1e9;
  for (int index = 0; index < 12; ++index) {
    TimedPose tp = still;
    tp.index = index;
    const ExposureChange e = FrameExposure(jittered, AerialSequence::kStills, index);
    const double ratio =
        LinearMean(RenderSurveyFrame(*b, tp, AerialSequence::kStills).image) / reference;
    EXPECT_NEAR(ratio, e.gain, 0.06) << "frame " << index;
    EXPECT_GT(ratio, 1.0 - f - 0.06);
    EXPECT_LT(ratio, 1.0 + f + 0.06);
    lo = std::min(lo, ratio);
    hi = std::max(hi, ratio);
  }
  EXPECT_GT(hi - lo, f) << "12 frames should span most of [1 - F, 1 + F]";
  // Same seed -> identical frames; another seed -> other exposures.
  auto again = BuildScene(jittered);
  ASSERT_TRUE(again.ok());
  const cv::Mat x = RenderSurveyFrame(*b, still, AerialSequence::kStills).image;
  const cv::Mat y = RenderSurveyFrame(*again, still, AerialSequence::kStills).image;
  EXPECT_EQ(cv::norm(x, y, cv::NORM_INF), 0.0);
  SceneOptions other = jittered;
  other.seed = 6;
  EXPECT_NE(FrameExposure(other, AerialSequence::kStills, 4).gain,
            FrameExposure(jittered, AerialSequence::kStills, 4).gain);
  EXPECT_NE(FrameExposure(jittered, AerialSequence::kVideo, 4).gain,
            FrameExposure(jittered, AerialSequence::kStills, 4).gain);
}

TEST(SimHardSurvey, ObliqueLegRollsOneLineOnly) {
  SceneOptions o = Small();
  o.survey.oblique_roll_deg = 15.0;
  for (double jitter : {0.0, o.survey.tilt_jitter_deg}) {
    SurveyOptions s = o.survey;
    s.tilt_jitter_deg = jitter;
    auto survey = PlanSurvey(s, o.aerial_camera);
    ASSERT_TRUE(survey.ok()) << survey.status().ToString();
    ASSERT_EQ(survey->oblique_line, survey->lines / 2);
    // Rolls of the jitter combine with the oblique roll within about the jitter's amplitude.
    const double tol = jitter > 0 ? 1.3 * jitter : 1e-6;
    int oblique = 0;
    for (const TimedPose& tp : survey->stills) {
      const double roll = RollRightDeg(tp.cam_from_world);
      if (tp.line == survey->oblique_line) {
        ++oblique;
        EXPECT_NEAR(roll, 15.0, tol) << tp.name;
      } else {
        EXPECT_NEAR(roll, 0.0, tol) << tp.name;
      }
    }
    EXPECT_EQ(oblique, survey->per_line);
    // Video frames on that line are rolled too, those in the turns are not.
    int video_oblique = 0;
    for (const TimedPose& tp : survey->video) {
      const double roll = RollRightDeg(tp.cam_from_world);
      if (tp.line == survey->oblique_line) {
        ++video_oblique;
        EXPECT_NEAR(roll, 15.0, tol);
      } else if (tp.line < 0 && jitter == 0.0) {
        EXPECT_LT(std::abs(roll), 1e-6);
      }
    }
    EXPECT_GT(video_oblique, 5);
  }
  // Another line by number; a line that is not flown is an error.
  SurveyOptions s = o.survey;
  s.oblique_line = 0;
  auto first = PlanSurvey(s, o.aerial_camera);
  ASSERT_TRUE(first.ok());
  EXPECT_NEAR(RollRightDeg(first->stills[0].cam_from_world), 15.0, 1.3 * s.tilt_jitter_deg);
  s.oblique_line = 1;
  s.gap_first_line = 1;
  s.gap_lines = 1;
  EXPECT_FALSE(PlanSurvey(s, o.aerial_camera).ok());
  s.oblique_line = 9;
  s.gap_lines = 0;
  EXPECT_FALSE(PlanSurvey(s, o.aerial_camera).ok());
}

// Issue 13's weak-texture case: poor terrain with 60 % forward overlap plans and renders.
TEST(SimHardSurvey, PoorTerrainAtSixtyPercentForwardOverlap) {
  SceneOptions o = Small(TerrainType::kPoor);
  o.survey.forward_overlap = 0.6;
  ASSERT_TRUE(o.Check().ok());
  auto scene = BuildScene(o);
  ASSERT_TRUE(scene.ok()) << scene.status().ToString();
  const CameraModel& cam = o.aerial_camera;
  const auto& stills = scene->survey.stills;
  ASSERT_GE(scene->survey.per_line, 3);
  for (size_t k = 1; k < stills.size(); ++k) {
    if (stills[k].line != stills[k - 1].line) continue;
    const Eigen::Vector3d a = stills[k - 1].cam_from_world.Centre();
    const Eigen::Vector3d b = stills[k].cam_from_world.Centre();
    const double along = std::min(a.z(), b.z()) * cam.height / cam.fy;
    const double overlap = 1.0 - std::abs(b.y() - a.y()) / along;
    EXPECT_GT(overlap, 0.55);
    EXPECT_LT(overlap, 0.65);
  }
  // The poor terrain still shows texture (a flat, featureless frame would be a broken render).
  cv::Scalar mean, sd;
  cv::meanStdDev(Gray64(RenderSurveyFrame(*scene, stills[1], AerialSequence::kStills).image), mean,
                 sd);
  EXPECT_GT(sd[0], 3.0);
  EXPECT_GT(mean[0], 40.0);
  EXPECT_LT(mean[0], 220.0);
}

// scene.json records each option when it is on, and nothing when it is off; the hard scene is
// byte-identical between two runs.
TEST(SimHardSurvey, SceneJsonRecordsTheOptionsAndFilesAreDeterministic) {
  SceneOptions o = Tiny();
  o.survey.video_fps = 0.0;
  o.write_rover_images = o.write_truth_images = false;
  const std::string plain_dir = TempDir("plain");
  ASSERT_TRUE(WriteScene(o, plain_dir).ok());
  auto plain = nlohmann::json::parse(*ReadFileToString(plain_dir + "/scene.json"));
  for (const char* key :
       {"gap_lines", "gap_stills", "oblique_leg", "motion_blur", "exposure_jitter"}) {
    EXPECT_EQ(plain["survey"].count(key), 0u) << key;
  }
  EXPECT_FALSE(fs::exists(plain_dir + "/aerial/exposure.csv"));

  o.survey.gap_first_line = 1;
  o.survey.gap_lines = 1;
  o.survey.gap_first_still = 1;
  o.survey.gap_stills = 2;
  o.survey.oblique_roll_deg = 15.0;
  o.survey.oblique_line = 2;
  o.survey.motion_blur_px = 2.0;
  o.aerial_exposure_jitter = 0.3;
  const std::string a = TempDir("a"), b = TempDir("b");
  auto sa = WriteScene(o, a);
  ASSERT_TRUE(sa.ok()) << sa.status().ToString();
  ASSERT_TRUE(WriteScene(o, b).ok());
  const auto fa = ReadTree(a), fb = ReadTree(b);
  ASSERT_EQ(fa.size(), fb.size());
  for (const auto& [name, bytes] : fa) {
    EXPECT_TRUE(bytes == fb.at(name)) << name << " differs between two runs with the same seed";
  }
  auto j = nlohmann::json::parse(fa.at("scene.json"));
  const auto& s = j["survey"];
  EXPECT_EQ(s["gap_lines"]["first"], 1);
  EXPECT_EQ(s["gap_lines"]["count"], 1);
  EXPECT_EQ(s["gap_stills"]["first"], 1);
  EXPECT_EQ(s["gap_stills"]["count"], 2);
  EXPECT_EQ(s["oblique_leg"]["line"], 2);
  EXPECT_EQ(s["oblique_leg"]["roll_deg"], 15.0);
  EXPECT_EQ(s["motion_blur"]["still_px"], 2.0);
  EXPECT_EQ(s["motion_blur"]["subframes"], 5);
  EXPECT_EQ(s["exposure_jitter"]["jitter"], 0.3);
  const int per_line =
      (plain["counts"]["aerial_images"].get<int>()) / plain["survey"]["lines"].get<int>();
  EXPECT_EQ(j["counts"]["aerial_images"], 3 * per_line - 2);
  // exposure.csv lists every still's gain.
  const std::string& csv = fa.at("aerial/exposure.csv");
  EXPECT_EQ(csv.rfind("name,gain,gamma_power\n000000.png,", 0), 0u);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 3 * per_line - 2 + 1);
  fs::remove_all(plain_dir);
  fs::remove_all(a);
  fs::remove_all(b);
}

}  // namespace
}  // namespace helimap::sim
