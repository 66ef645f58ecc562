// The metrics tool on hand-made cases with known answers.
#include "sim/evaluate.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>

#include "base/file_util.h"
#include "tests/skip_or_fail.h"

namespace helimap::sim {
namespace {

namespace fs = std::filesystem;

// A truth folder with 10 rover steps along x (x = step, y = 0, heading 0) and 2 aerial stills.
std::string MakeTruth() {
  const std::string d =
      (fs::temp_directory_path() / ("helimap_eval_" + std::to_string(getpid()))).string();
  fs::remove_all(d);
  EXPECT_TRUE(CreateDirectories(d + "/rover").ok());
  EXPECT_TRUE(CreateDirectories(d + "/aerial").ok());
  std::string path = "step,time_s,x_m,y_m,z_m,heading_rad,slip\n";
  std::string poses = "name,time_s,qw,qx,qy,qz,tx,ty,tz\n";
  for (int k = 0; k < 10; ++k) {
    path += std::to_string(k) + "," + std::to_string(k) + "," + std::to_string(k) + ",0,0,0,0\n";
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.png", k);
    poses += std::string(name) + ",0,1,0,0,0,0,0,0\n";
  }
  EXPECT_TRUE(WriteFileAtomically(d + "/rover/path.csv", path).ok());
  EXPECT_TRUE(WriteFileAtomically(d + "/rover/poses.csv", poses).ok());
  // Identity rotation, t = -C: centres (1, 2, 5) and (3, 2, 5).
  EXPECT_TRUE(WriteFileAtomically(d + "/aerial/poses.csv",
                                  "name,time_s,qw,qx,qy,qz,tx,ty,tz\n"
                                  "000000.png,0,1,0,0,0,-1,-2,-5\n"
                                  "000001.png,1,1,0,0,0,-3,-2,-5\n")
                  .ok());
  return d;
}

TEST(SimEvaluate, PercentileInterpolatesLikeNumpy) {
  EXPECT_DOUBLE_EQ(Percentile({1, 2, 3, 4, 5, 6, 7, 8, 9, 10}, 50), 5.5);
  EXPECT_NEAR(Percentile({1, 2, 3, 4, 5, 6, 7, 8, 9, 10}, 95), 9.55, 1e-12);
  EXPECT_DOUBLE_EQ(Percentile({4}, 95), 4.0);
  EXPECT_TRUE(std::isnan(Percentile({}, 50)));
  EXPECT_TRUE(EvaluationOptions().Check().ok());
}

TEST(SimEvaluate, KnownErrorsGiveKnownFigures) {
  const std::string dir = MakeTruth();
  auto truth = ReadGroundTruth(dir);
  ASSERT_TRUE(truth.ok()) << truth.status().ToString();
  // Step k is estimated with a y offset of 0.1 * k metres (errors 0, 0.1, ..., 0.9) and heading
  // errors of k degrees; steps 0-2 are not converged, 3.. are; one unknown key.
  std::string csv = "name_or_step,x_m,y_m,heading_rad,converged\n";
  for (int k = 0; k < 10; ++k) {
    csv += std::to_string(k) + "," + std::to_string(k) + "," + std::to_string(0.1 * k) + "," +
           std::to_string(k * M_PI / 180.0) + "," + (k >= 3 ? "1" : "0") + "\n";
  }
  csv += "42,0,0,0,1\n";
  auto est = ParseEstimates(csv, "est.csv");
  ASSERT_TRUE(est.ok()) << est.status().ToString();
  auto r = Evaluate(*truth, *est, EvaluationOptions());
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->frames.size(), 10u);
  EXPECT_EQ(r->unmatched, 1);
  EXPECT_NEAR(r->median_position_m, 0.45, 1e-9);
  EXPECT_NEAR(r->p95_position_m, 0.855, 1e-9);
  EXPECT_NEAR(r->max_position_m, 0.9, 1e-9);
  EXPECT_NEAR(r->median_heading_deg, 4.5, 1e-4);  // CSV holds 6 decimals.
  // (0.25 m, 2 deg): k = 0, 1 -> 20 %. (0.5 m, 5 deg): k = 0..4 -> 50 %. (5 m, 10 deg): all.
  EXPECT_NEAR(r->recall_025_2, 20.0, 1e-9);
  EXPECT_NEAR(r->recall_05_5, 50.0, 1e-9);
  EXPECT_NEAR(r->recall_5_10, 100.0, 1e-9);
  EXPECT_TRUE(r->has_convergence);
  EXPECT_EQ(r->updates_to_converge, 4);
  EXPECT_FALSE(r->converged_to_wrong_place);
  EXPECT_EQ(r->updates_to_settle, -1);  // The last error (0.9 m) is above 0.5 m.
  const std::string json = EvaluationToJson(*r);
  EXPECT_NE(json.find("\"updates_to_converge\": 4"), std::string::npos);
  EXPECT_NE(EvaluationToHtml(*r, "t", "plot.png").find("<img src=\"plot.png\""), std::string::npos);
  fs::remove_all(dir);
}

TEST(SimEvaluate, WrongConvergenceAndNamesAndAerialKeys) {
  const std::string dir = MakeTruth();
  auto truth = ReadGroundTruth(dir);
  ASSERT_TRUE(truth.ok());
  // Converges at update 2, but to a place 3 m off; later settles on the truth.
  auto est = ParseEstimates(
      "name_or_step,x_m,y_m,converged\n"
      "000000.png,0,5,0\n"
      "rover/images/000001.png,1,3,1\n"
      "2,2,0.1,1\n"
      "3,3,0.0,1\n",
      "e.csv");
  ASSERT_TRUE(est.ok());
  auto r = Evaluate(*truth, *est, EvaluationOptions());
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->frames.size(), 4u);
  EXPECT_EQ(r->updates_to_converge, 2);
  EXPECT_TRUE(r->converged_to_wrong_place);
  EXPECT_EQ(r->wrong_place_updates, 1);
  EXPECT_EQ(r->updates_to_settle, 3);
  EXPECT_FALSE(r->has_heading);
  // Recall without headings is position-only.
  EXPECT_NEAR(r->recall_025_2, 50.0, 1e-9);
  // Aerial stills by name: centre from -R^T t.
  auto ea =
      ParseEstimates("name_or_step,x_m,y_m,z_m\naerial/images/000001.png,3,2.5,5.2\n", "a.csv");
  ASSERT_TRUE(ea.ok());
  auto ra = Evaluate(*truth, *ea, EvaluationOptions());
  ASSERT_TRUE(ra.ok());
  EXPECT_NEAR(ra->frames[0].position_error_m, 0.5, 1e-9);
  EXPECT_NEAR(ra->frames[0].z_error_m, 0.2, 1e-9);
  fs::remove_all(dir);
}

TEST(SimEvaluate, BadInputIsAClearError) {
  auto no_header = ParseEstimates("", "e.csv");
  ASSERT_FALSE(no_header.ok());
  EXPECT_NE(no_header.status().message().find("e.csv"), std::string::npos);
  EXPECT_FALSE(ParseEstimates("foo,bar\n1,2\n", "e.csv").ok());
  auto bad_num = ParseEstimates("name_or_step,x_m,y_m\n1,abc,2\n", "e.csv");
  ASSERT_FALSE(bad_num.ok());
  EXPECT_NE(bad_num.status().message().find("e.csv:2"), std::string::npos);
  EXPECT_FALSE(ParseEstimates("name_or_step,x_m,y_m\n1,2\n", "e.csv").ok());
  EXPECT_FALSE(ParseEstimates("name_or_step,x_m,y_m,converged\n1,2,3,yes\n", "e.csv").ok());
  EXPECT_FALSE(ReadGroundTruth("/nonexistent/scene").ok());
  const std::string dir = MakeTruth();
  auto truth = ReadGroundTruth(dir);
  ASSERT_TRUE(truth.ok());
  auto none = ParseEstimates("name_or_step,x_m,y_m\n99,0,0\n", "e.csv");
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(Evaluate(*truth, *none, EvaluationOptions()).ok());
  fs::remove_all(dir);
}

// Step numbers outside int's range (or not integers) are errors naming the line, not an
// undefined double-to-int conversion.
TEST(SimEvaluate, StepNumbersAreRangeChecked) {
  ASSERT_TRUE(ParseParticles("step,x_m,y_m,weight\n3,0,0,1\n", "p.csv").ok());
  for (const char* step : {"1e300", "-1e300", "2147483648", "0.5"}) {
    auto p = ParseParticles(std::string("step,x_m,y_m\n") + step + ",0,0\n", "p.csv");
    ASSERT_FALSE(p.ok()) << step;
    EXPECT_NE(p.status().message().find("p.csv:2"), std::string::npos) << p.status().message();
  }
}

TEST(SimEvaluate, CliPrintsFiguresAndWritesPlot) {
  const char* bin = std::getenv("HELIMAP_BIN_DIR");
  if (bin == nullptr) HELIMAP_SKIP_OR_FAIL("HELIMAP_BIN_DIR not set (run through ctest)");
  const std::string dir = MakeTruth();
  ASSERT_TRUE(WriteFileAtomically(dir + "/est.csv", "name_or_step,x_m,y_m\n0,0,0.3\n1,1,0\n").ok());
  const std::string cmd = std::string(bin) + "/evaluate --truth " + dir + " --estimate " + dir +
                          "/est.csv --json --plot " + dir + "/plot.png --html " + dir +
                          "/r.html > " + dir + "/out.json";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  auto out = ReadFileToString(dir + "/out.json");
  ASSERT_TRUE(out.ok());
  EXPECT_NE(out->find("\"median\": 0.15"), std::string::npos) << *out;
  EXPECT_TRUE(PathExists(dir + "/plot.png"));
  EXPECT_TRUE(PathExists(dir + "/r.html"));
  const std::string bad = std::string(bin) + "/evaluate --truth " + dir + " --estimate " + dir +
                          "/missing.csv 2>/dev/null";
  EXPECT_NE(std::system(bad.c_str()), 0);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace helimap::sim

namespace helimap {
namespace sim {
namespace {

// A map frame that differs from the world by a known similarity is aligned back exactly, and
// estimates made in the map frame score as if made in the world.
TEST(SimEvaluate, AlignsAMapFrameToTheWorld) {
  GroundTruth truth;
  truth.dir = "scene";
  const double kScale = 0.37, kYaw = 0.8;
  const Eigen::Matrix3d R_map_from_world =
      Eigen::AngleAxisd(kYaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Vector3d t_map_from_world(4.0, -2.0, 1.5);
  std::vector<std::pair<std::string, Eigen::Vector3d>> centres;
  for (int i = 0; i < 6; ++i) {
    TruthFrame f;
    f.name = "00000" + std::to_string(i) + ".png";
    f.aerial = true;
    f.x_m = 1.0 + i;
    f.y_m = 2.0 * (i % 2);
    f.z_m = 5.0 + 0.1 * i;
    truth.aerial.push_back(f);
    const Eigen::Vector3d map =
        kScale * R_map_from_world * Eigen::Vector3d(f.x_m, f.y_m, f.z_m) + t_map_from_world;
    centres.emplace_back("images/" + f.name, map);
  }
  auto alignment = AlignMapToTruth(truth, centres);
  ASSERT_TRUE(alignment.ok()) << alignment.status().ToString();
  EXPECT_EQ(alignment->num_images, 6);
  EXPECT_NEAR(alignment->scale, 1.0 / kScale, 1e-9);
  EXPECT_NEAR(alignment->yaw_rad, -kYaw, 1e-9);
  EXPECT_LT(alignment->rms_m, 1e-9);

  // A rover estimate at world (3, 1) heading 0.1 rad, expressed in the map frame.
  const Eigen::Vector3d map_pt =
      kScale * R_map_from_world * Eigen::Vector3d(3.0, 1.0, 0.0) + t_map_from_world;
  std::vector<PoseEstimate> estimates(1);
  estimates[0].key = "0";
  estimates[0].x_m = map_pt.x();
  estimates[0].y_m = map_pt.y();
  estimates[0].heading_rad = 0.1 + kYaw;
  ApplyAlignment(*alignment, &estimates);
  EXPECT_NEAR(estimates[0].x_m, 3.0, 1e-9);
  EXPECT_NEAR(estimates[0].y_m, 1.0, 1e-9);
  EXPECT_NEAR(estimates[0].heading_rad, 0.1, 1e-9);

  // Too few images matched by name is a clear error.
  centres.resize(2);
  auto too_few = AlignMapToTruth(truth, centres);
  EXPECT_EQ(too_few.status().code(), StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace sim
}  // namespace helimap
