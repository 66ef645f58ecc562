// End to end on the simulator: a `small` Mars-yard scene generated in-process, an oracle map
// package from its ground truth (oracle_map.h), the rover traverse tracked with odometry through
// RoverTracker (bird's-eye matching, PnP, particle filter), then the `localizer sequence` CLI and
// the simulator's `evaluate` on the same scene.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "base/file_util.h"
#include "localizer/io.h"
#include "localizer/localizer.h"
#include "localizer/tracker.h"
#include "sim/evaluate.h"
#include "sim/scene.h"
#include "tests/localizer/oracle_map.h"

namespace helimap {
namespace localizer {
namespace {

constexpr double kPi = 3.14159265358979323846;

class SimEndToEnd : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(::testing::TempDir() + "/localizer_sim_e2e");
    auto o = sim::SceneOptions::FromPreset("small", sim::TerrainType::kRich, /*seed=*/1);
    ASSERT_TRUE(o.ok()) << o.status().ToString();
    o->survey.video_fps = 0;  // No video: the localizer uses the stills only.
    auto scene = sim::WriteScene(*o, *dir_);
    ASSERT_TRUE(scene.ok()) << scene.status().ToString();
    auto map = testing::BuildOracleMap(*dir_, *dir_ + "/oracle.hmap", testing::OracleMapOptions());
    ASSERT_TRUE(map.ok()) << map.status().ToString();
    summary_ = new testing::OracleMapSummary(*map);
  }
  static void TearDownTestSuite() {
    delete dir_;
    delete summary_;
  }
  static std::string* dir_;
  static testing::OracleMapSummary* summary_;
};
std::string* SimEndToEnd::dir_ = nullptr;

// Rover frame 5 of the fixture's traverse with its camera and mount.
struct RoverFrame {
  bool ok = false;
  std::string error;
  CameraIntrinsics camera;
  CameraMount mount;
  cv::Mat image;
};
RoverFrame Frame5(const std::string& dir) {
  RoverFrame f;
  auto camera = ReadCameraJson(dir + "/rover/cameras.json");
  auto mount = ReadMountJson(dir + "/rover/mount.json");
  auto image = ReadImage(dir + "/rover/images/000005.png");
  if (!camera.ok() || !mount.ok() || !image.ok()) {
    f.error = !camera.ok()  ? camera.status().ToString()
              : !mount.ok() ? mount.status().ToString()
                            : image.status().ToString();
    return f;
  }
  f.camera = *camera;
  f.mount = *mount;
  f.image = *image;
  f.ok = true;
  return f;
}
testing::OracleMapSummary* SimEndToEnd::summary_ = nullptr;

TEST_F(SimEndToEnd, OracleMapHasMultiViewLandmarks) {
  EXPECT_EQ(summary_->images, 28);
  EXPECT_GT(summary_->landmarks, 1000);
  EXPECT_GT(summary_->mean_track_length, 2.5);
  auto loc = Localizer::Open(*dir_ + "/oracle.hmap", LocalizerOptions());
  ASSERT_TRUE(loc.ok()) << loc.status().ToString();
  // 3.5 m altitude, fx 400: 8.75 mm per pixel over flat-ish ground.
  EXPECT_NEAR(loc->map_gsd_m_per_px(), 0.00875, 0.0008);
  EXPECT_GT(loc->bounds().Width(), 4.0);
}

TEST_F(SimEndToEnd, TraverseConvergesAndStaysWithinHalfAMetre) {
  auto camera = ReadCameraJson(*dir_ + "/rover/cameras.json");
  auto mount = ReadMountJson(*dir_ + "/rover/mount.json");
  auto odo = ReadOdometryCsv(*dir_ + "/rover/odometry.csv");
  auto truth = ReadPathCsv(*dir_ + "/rover/path.csv");
  auto frames = ListImages(*dir_ + "/rover/images");
  ASSERT_TRUE(camera.ok() && mount.ok() && odo.ok() && truth.ok() && frames.ok());
  LocalizerOptions lo;
  lo.mount = *mount;
  auto loc = Localizer::Open(*dir_ + "/oracle.hmap", lo);
  ASSERT_TRUE(loc.ok()) << loc.status().ToString();
  RoverTracker::Options to;
  to.filter.mode_cell_m = 0.5;  // An 8 m map: finer modes than the 22 m yard's defaults.
  to.filter.mode_radius_m = 1.0;
  RoverTracker tracker(&*loc, *camera, to);
  int converged_at = -1, after = 0, within = 0, wrong = 0, with_pnp = 0;
  double max_err_after = 0;
  for (size_t k = 0; k < frames->size(); ++k) {
    auto image = ReadImage((*frames)[k]);
    ASSERT_TRUE(image.ok());
    auto step = tracker.Step(k == 0 ? nullptr : &(*odo)[k].u, *image);
    ASSERT_TRUE(step.ok()) << step.status().ToString();
    const BeliefSummary& b = step->belief;
    const Pose2& t = (*truth)[k].pose;
    const double e = std::hypot(b.mean.x_m - t.x_m, b.mean.y_m - t.y_m);
    const double eh = std::abs(WrapAngle(b.mean.heading_rad - t.heading_rad)) * 180 / kPi;
    with_pnp += step->pnp_pose ? 1 : 0;
    if (b.converged && e > 2.0) ++wrong;
    if (converged_at < 0 && b.converged) converged_at = static_cast<int>(k) + 1;
    if (converged_at > 0) {
      ++after;
      within += (e < 0.5 && eh < 5.0) ? 1 : 0;
      max_err_after = std::max(max_err_after, e);
    }
  }
  // Measured: converged at update 3, 28/28 within 0.5 m / 5 deg, max error ~0.1 m, 27 PnP poses.
  EXPECT_GT(converged_at, 0);
  EXPECT_LE(converged_at, 8);
  EXPECT_EQ(wrong, 0);
  EXPECT_GE(within, static_cast<int>(std::ceil(0.95 * after)));
  EXPECT_LT(max_err_after, 0.3);
  EXPECT_GE(with_pnp, 20);
}

TEST_F(SimEndToEnd, PerspectiveMatchingFailsWhereBirdsEyeSucceeds) {
  // The reason the bird's-eye view is the default: the same frame without it matches no map image
  // strongly (45 deg oblique view vs nadir stills), with it several.
  const RoverFrame f = Frame5(*dir_);
  ASSERT_TRUE(f.ok) << f.error;
  const auto& camera = f.camera;
  const auto& mount = f.mount;
  const auto& image = f.image;
  LocalizerOptions lo;
  lo.mount = mount;
  auto bev = Localizer::Open(*dir_ + "/oracle.hmap", lo);
  lo.birds_eye = false;
  auto persp = Localizer::Open(*dir_ + "/oracle.hmap", lo);
  ASSERT_TRUE(bev.ok() && persp.ok());
  auto rb = bev->LocalizeImage(image, camera, nullptr);
  auto rp = persp->LocalizeImage(image, camera, nullptr);
  ASSERT_TRUE(rb.ok() && rp.ok());
  EXPECT_TRUE(rb->localized);
  EXPECT_GE(rb->candidates.size(), 3u);
  EXPECT_GT(rb->num_matches, rp->num_matches);
  EXPECT_FALSE(rp->localized);
  // The candidates' headings agree with the truth (path.csv step 5).
  auto truth = ReadPathCsv(*dir_ + "/rover/path.csv");
  ASSERT_TRUE(truth.ok());
  ASSERT_TRUE(rb->candidates[0].has_heading);
  EXPECT_LT(
      std::abs(WrapAngle(rb->candidates[0].observed_heading_rad - (*truth)[5].pose.heading_rad)),
      0.2);
}

TEST_F(SimEndToEnd, SequenceCliOutputIsScoredByEvaluate) {
  const char* bin = std::getenv("HELIMAP_BIN_DIR");
  ASSERT_NE(bin, nullptr) << "HELIMAP_BIN_DIR is set by CTest";
  const std::string track = *dir_ + "/track.csv";
  const std::string plot = *dir_ + "/belief.png";
  const std::string cmd = std::string(bin) + "/localizer sequence --map " + *dir_ +
                          "/oracle.hmap --images " + *dir_ + "/rover/images --odometry " + *dir_ +
                          "/rover/odometry.csv --truth " + *dir_ + "/rover/path.csv --out " +
                          track + " --plot " + plot + " --particles 1500 2>/dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  EXPECT_TRUE(PathExists(plot));
  auto gt = sim::ReadGroundTruth(*dir_);
  auto est = sim::ReadEstimates(track);
  ASSERT_TRUE(gt.ok()) << gt.status().ToString();
  ASSERT_TRUE(est.ok()) << est.status().ToString();
  auto r = sim::Evaluate(*gt, *est, sim::EvaluationOptions());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->unmatched, 0);
  EXPECT_TRUE(r->has_convergence);
  EXPECT_GT(r->updates_to_converge, 0);
  EXPECT_LE(r->updates_to_converge, 8);
  EXPECT_FALSE(r->converged_to_wrong_place);
  EXPECT_LT(r->median_position_m, 0.15);
  EXPECT_GE(r->recall_05_5, 85.0);
}

TEST_F(SimEndToEnd, FastPassIsKeptOnlyWithAnUnambiguousPoseElseTheFullSearchRuns) {
  const RoverFrame f = Frame5(*dir_);
  ASSERT_TRUE(f.ok) << f.error;
  const auto& camera = f.camera;
  const auto& mount = f.mount;
  const auto& image = f.image;
  const auto localize = [&](const FastPassOptions& fp) {
    LocalizerOptions lo;
    lo.mount = mount;
    lo.fast_pass = fp;
    auto loc = Localizer::Open(*dir_ + "/oracle.hmap", lo);
    EXPECT_TRUE(loc.ok()) << loc.status().ToString();
    auto r = loc->LocalizeImage(image, camera, nullptr);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return std::move(r).value();
  };
  FastPassOptions off;
  off.enabled = false;
  const LocalizationResult full = localize(off);
  ASSERT_TRUE(full.localized && full.pnp);
  EXPECT_FALSE(full.fast_pass);
  ASSERT_GT(full.num_query_features, 300);

  // The default first pass does not apply to a query with fewer points than it keeps.
  EXPECT_LT(full.num_query_features, FastPassOptions().max_features);
  EXPECT_FALSE(localize(FastPassOptions()).fast_pass);

  // A first pass on the 200 strongest points with a pose of >= 10 inliers is kept.
  FastPassOptions easy;
  easy.max_features = 200;
  easy.checks = 16;
  easy.accept_pnp_inliers = 10;
  const LocalizationResult fast = localize(easy);
  EXPECT_TRUE(fast.fast_pass);
  EXPECT_EQ(fast.num_query_features, full.num_query_features);
  EXPECT_LE(fast.num_matches, 200);
  EXPECT_LT(fast.num_matches, full.num_matches);
  ASSERT_TRUE(fast.rover_pose && full.rover_pose);
  EXPECT_LT(std::hypot(fast.rover_pose->x_m - full.rover_pose->x_m,
                       fast.rover_pose->y_m - full.rover_pose->y_m),
            0.05);

  // An unreachable inlier count: the full search runs and gives exactly the result without the
  // first pass (same matches, candidates and pose); only the time includes both passes.
  FastPassOptions strict = easy;
  strict.accept_pnp_inliers = 100000;
  const LocalizationResult fallback = localize(strict);
  EXPECT_FALSE(fallback.fast_pass);
  EXPECT_EQ(fallback.num_matches, full.num_matches);
  ASSERT_EQ(fallback.candidates.size(), full.candidates.size());
  for (size_t i = 0; i < full.candidates.size(); ++i) {
    EXPECT_EQ(fallback.candidates[i].image_id, full.candidates[i].image_id);
    EXPECT_EQ(fallback.candidates[i].probability, full.candidates[i].probability);
  }
  ASSERT_TRUE(fallback.pnp);
  EXPECT_EQ(fallback.pnp->num_inliers, full.pnp->num_inliers);
  EXPECT_EQ(fallback.rover_pose->x_m, full.rover_pose->x_m);

  FastPassOptions bad;
  bad.checks = 0;
  LocalizerOptions lo;
  lo.fast_pass = bad;
  EXPECT_FALSE(Localizer::Open(*dir_ + "/oracle.hmap", lo).ok());
}

// Runs `localizer image` on rover frame 5 with extra arguments; returns the exit code and leaves
// stdout in *out and stderr in *err.
int RunImageCli(const std::string& dir, const std::string& extra, std::string* out,
                std::string* err) {
  const char* bin = std::getenv("HELIMAP_BIN_DIR");
  if (bin == nullptr) return -1;
  const std::string cmd = std::string(bin) + "/localizer image --map " + dir +
                          "/oracle.hmap --image " + dir + "/rover/images/000005.png --json " +
                          extra + " >" + dir + "/cli.out 2>" + dir + "/cli.err";
  const int status = std::system(cmd.c_str());
  auto o = ReadFileToString(dir + "/cli.out");
  auto e = ReadFileToString(dir + "/cli.err");
  *out = o.ok() ? *o : "";
  *err = e.ok() ? *e : "";
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST_F(SimEndToEnd, ImageCliAppliesTheQueryOptions) {
  ASSERT_NE(std::getenv("HELIMAP_BIN_DIR"), nullptr) << "HELIMAP_BIN_DIR is set by CTest";
  std::string out, err;
  ASSERT_EQ(RunImageCli(*dir_, "", &out, &err), 0) << err;
  const nlohmann::json base = nlohmann::json::parse(out);
  EXPECT_TRUE(base["localized"].get<bool>());
  EXPECT_FALSE(base["pose"].is_null());
  const int features = base["num_query_features"].get<int>();
  EXPECT_GT(features, 150);

  // Fewer query points, no PnP, at most 2 candidates: all three visible in the output.
  ASSERT_EQ(RunImageCli(*dir_, "--query-max-features 150 --no-pnp --max-candidates 2", &out, &err),
            0)
      << err;
  const nlohmann::json few = nlohmann::json::parse(out);
  EXPECT_LE(few["num_query_features"].get<int>(), 150);
  EXPECT_TRUE(few["pose"].is_null());
  EXPECT_LE(few["candidates"].size(), 2u);

  // Weak-match rejection at an unreachable inlier count: honestly not localized (exit 3), and
  // without PnP or the ground fallback nothing else gives a pose.
  ASSERT_EQ(RunImageCli(*dir_, "--min-inliers 100000 --no-pnp --no-ground-ransac", &out, &err), 3)
      << err;
  const nlohmann::json none = nlohmann::json::parse(out);
  EXPECT_FALSE(none["localized"].get<bool>());
  EXPECT_TRUE(none["candidates"].empty());

  // A stricter ratio test keeps fewer matches; a lower query threshold finds more points.
  const int strict = RunImageCli(*dir_, "--ratio 0.6", &out, &err);
  ASSERT_TRUE(strict == 0 || strict == 3) << err;  // Localized or honestly not.
  EXPECT_LT(nlohmann::json::parse(out)["num_matches"].get<int>(), base["num_matches"].get<int>());
  ASSERT_EQ(RunImageCli(*dir_, "--query-hessian 200 --query-max-features 0", &out, &err), 0) << err;
  EXPECT_GT(nlohmann::json::parse(out)["num_query_features"].get<int>(), features);
  // Local contrast normalization changes what is detected (on this same-sun frame it flattens the
  // shading the map's descriptors saw and matches less: it is meant for a changed sun).
  const int local = RunImageCli(*dir_, "--contrast local --local-contrast-sigma 4", &out, &err);
  ASSERT_TRUE(local == 0 || local == 3) << err;
  EXPECT_NE(nlohmann::json::parse(out)["num_query_features"].get<int>(), features);

  // Bad values are refused with the option named.
  EXPECT_NE(RunImageCli(*dir_, "--contrast sharpen", &out, &err), 0);
  EXPECT_NE(err.find("--contrast"), std::string::npos) << err;
  EXPECT_NE(RunImageCli(*dir_, "--checks many", &out, &err), 0);
  EXPECT_NE(err.find("checks"), std::string::npos) << err;
  EXPECT_NE(RunImageCli(*dir_, "--ratio 1.5", &out, &err), 0);
  EXPECT_NE(err.find("ratio"), std::string::npos) << err;
}

}  // namespace
}  // namespace localizer
}  // namespace helimap
