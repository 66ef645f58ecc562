// The real chain on the simulator, through the command-line tools: `simulate scene` (small, rich,
// seed 1) -> `mapbuilder build` (features, matching, COLMAP mapper, GPS geo-registration) ->
// `tiler build` -> `localizer sequence` -> `evaluate --map` (which aligns the map frame to the
// world through the aerial camera centres). Unlike sim_e2e (an oracle map from the ground truth),
// the map here has the map builder's landmarks, real tracks and a frame registered to noisy GPS;
// the tiled variants carry per-tile search descriptors, codecs and prebuilt indices.
//
// About 21 s on an idle machine (the simulator and the map builder dominate; minutes when the
// machine is loaded), so it runs with the other tests (label "e2e").
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <string>

#include "base/file_util.h"
#include "featuredb/package_reader.h"
#include "localizer/io.h"
#include "localizer/localizer.h"
#include "localizer/tracker.h"
#include "sim/evaluate.h"
#include "tests/skip_or_fail.h"

namespace helimap {
namespace localizer {
namespace {

std::string Bin(const std::string& tool) {
  const char* bin = std::getenv("HELIMAP_BIN_DIR");
  return std::string(bin != nullptr ? bin : "build/bin") + "/" + tool;
}

// Runs a command with its output in `log`; returns the exit code.
int RunTool(const std::string& command, const std::string& log) {
  const int rc = std::system((command + " >" + log + " 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

class RealChain : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(::testing::TempDir() + "/localizer_real_chain");
    if (std::system("colmap help > /dev/null 2>&1") != 0) {
      skip_ = new std::string("colmap not installed");
      return;
    }
    const std::string& d = *dir_;
    const std::string log = d + ".log";
    ASSERT_EQ(RunTool("rm -rf " + d + " && mkdir -p " + d, log), 0);
    ASSERT_EQ(
        RunTool(Bin("simulate") + " scene --terrain rich --seed 1 --preset small --no-video " +
                    "--rover-steps 24 --out " + d + "/scene",
                log),
        0)
        << "see " << log;
    ASSERT_EQ(RunTool(Bin("mapbuilder") + " build --images " + d + "/scene/aerial/images --out " +
                          d + "/map.hmap",
                      log),
              0)
        << "see " << log;
    ASSERT_EQ(RunTool(Bin("tiler") + " build " + d + "/map.hmap --out " + d + "/tiled.hmap", log),
              0)
        << "see " << log;
    // 3 m tiles (a 4x3 grid over the map), product-quantized search rows, one codebook for all
    // tiles (stored in the first).
    ASSERT_EQ(RunTool(Bin("tiler") + " build " + d + "/map.hmap --out " + d +
                          "/tiled_pq.hmap --tile-size 3 --compress pca32-pq16 --shared-codebook",
                      log),
              0)
        << "see " << log;
    // The same grid with 8-bit PCA rows and a kd-tree blob per tile.
    ASSERT_EQ(RunTool(Bin("tiler") + " build " + d + "/map.hmap --out " + d +
                          "/tiled_u8.hmap --tile-size 3 --compress pca32-u8",
                      log),
              0)
        << "see " << log;
  }
  static void TearDownTestSuite() {
    delete dir_;
    delete skip_;
  }
  void SetUp() override {
    if (skip_ != nullptr) HELIMAP_SKIP_OR_FAIL(*skip_);
  }

  static Expected<Localizer> Open(const std::string& map) {
    LocalizerOptions o;
    HELIMAP_ASSIGN_OR_RETURN(o.mount, ReadMountJson(*dir_ + "/scene/rover/mount.json"));
    return Localizer::Open(*dir_ + "/" + map, o);
  }

  static std::string* dir_;
  static std::string* skip_;
};
std::string* RealChain::dir_ = nullptr;
std::string* RealChain::skip_ = nullptr;

TEST_F(RealChain, SequenceOnTiledMapConvergesAndEvaluates) {
  const std::string& d = *dir_;
  const std::string s = d + "/scene";
  const std::string cmd = Bin("localizer") + " sequence --map " + d + "/tiled.hmap --images " + s +
                          "/rover/images --odometry " + s + "/rover/odometry.csv --out " + d +
                          "/track.csv --particles 2000";
  ASSERT_EQ(RunTool(cmd, d + "/sequence.log"), 0) << cmd;
  // The subshell keeps evaluate's own redirections: RunTool redirects the command's output too.
  ASSERT_EQ(
      RunTool("(" + Bin("evaluate") + " --truth " + s + " --estimate " + d + "/track.csv --map " +
                  d + "/tiled.hmap --json > " + d + "/eval.json 2>" + d + "/eval.err)",
              d + "/eval.log"),
      0)
      << "evaluate failed; its stderr: " << [&] {
           auto err = ReadFileToString(d + "/eval.err");
           return err.ok() ? *err : err.status().ToString();
         }();
  auto text = ReadFileToString(d + "/eval.json");
  ASSERT_TRUE(text.ok()) << text.status().ToString();
  const nlohmann::json j = nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
  ASSERT_TRUE(j.is_object()) << *text;
  ASSERT_TRUE(j["convergence"].is_object()) << *text;
  const int converge = j["convergence"]["updates_to_converge"].get<int>();
  EXPECT_GT(converge, 0) << *text;
  EXPECT_LE(converge, 8) << *text;
  EXPECT_FALSE(j["convergence"]["converged_to_wrong_place"].get<bool>()) << *text;
  EXPECT_LT(j["position_error_m"]["median"].get<double>(), 0.2) << *text;
  EXPECT_GE(j["recall_percent"]["0.5m_5deg"].get<double>(), 75.0) << *text;
}

TEST_F(RealChain, CompressedTilesAreSearchedWithTheirStoredIndices) {
  auto frames = ListImages(*dir_ + "/scene/rover/images");
  auto camera = ReadCameraJson(*dir_ + "/scene/rover/cameras.json");
  ASSERT_TRUE(frames.ok() && camera.ok());
  auto image = ReadImage((*frames)[6]);
  ASSERT_TRUE(image.ok()) << image.status().ToString();
  for (const std::string map : {"tiled_pq.hmap", "tiled_u8.hmap"}) {
    SCOPED_TRACE(map);
    auto loc = Open(map);
    ASSERT_TRUE(loc.ok()) << loc.status().ToString();
    auto r = loc->LocalizeImage(*image, *camera, nullptr);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_GE(r->num_tiles_searched, 4);
    EXPECT_EQ(r->num_tiles_prebuilt_index, r->num_tiles_searched);
    EXPECT_EQ(r->num_tiles_compressed, r->num_tiles_searched);
    EXPECT_TRUE(r->localized) << r->message;
    ASSERT_TRUE(r->rover_pose.has_value());
    // A prior disc of 1 m around that pose searches fewer tiles and finds the same place.
    const PriorRegion prior{r->rover_pose->x_m, r->rover_pose->y_m, 1.0};
    auto rp = loc->LocalizeImage(*image, *camera, &prior);
    ASSERT_TRUE(rp.ok()) << rp.status().ToString();
    EXPECT_LT(rp->num_tiles_searched, r->num_tiles_searched);
    EXPECT_GE(rp->num_tiles_searched, 1);
    ASSERT_TRUE(rp->rover_pose.has_value());
    EXPECT_LT(std::hypot(rp->rover_pose->x_m - r->rover_pose->x_m,
                         rp->rover_pose->y_m - r->rover_pose->y_m),
              0.1);
  }
}

TEST_F(RealChain, UntiledMapBuilderPackageLocalizes) {
  auto loc = Open("map.hmap");
  ASSERT_TRUE(loc.ok()) << loc.status().ToString();
  auto frames = ListImages(*dir_ + "/scene/rover/images");
  auto camera = ReadCameraJson(*dir_ + "/scene/rover/cameras.json");
  ASSERT_TRUE(frames.ok() && camera.ok());
  int localized = 0, with_pose = 0;
  for (size_t k = 0; k < frames->size(); k += 4) {
    auto image = ReadImage((*frames)[k]);
    ASSERT_TRUE(image.ok());
    auto r = loc->LocalizeImage(*image, *camera, nullptr);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    localized += r->localized ? 1 : 0;
    with_pose += r->rover_pose ? 1 : 0;
    EXPECT_EQ(r->num_tiles_compressed, 0);
  }
  EXPECT_GE(localized, 5);  // Of 6 frames.
  EXPECT_GE(with_pose, 4);
}

// Scale and rotation (about the vertical, degrees) of the similarity that takes the package's
// camera centres onto the scene's true ones (sim::AlignMapToTruth, as `evaluate --map`): 1 and 0
// for a map with no registration error (the package frame's origin, the first GPS fix, only
// shifts it).
struct FrameError {
  double scale = 0.0;
  double yaw_deg = 0.0;
  double rms_m = 0.0;  // Camera centres after the similarity.
};
Expected<FrameError> FrameErrorOf(const std::string& package, const std::string& scene) {
  HELIMAP_ASSIGN_OR_RETURN(sim::GroundTruth truth, sim::ReadGroundTruth(scene));
  HELIMAP_ASSIGN_OR_RETURN(featuredb::PackageReader reader,
                           featuredb::PackageReader::Open(package));
  HELIMAP_ASSIGN_OR_RETURN(featuredb::MapPackage pkg, reader.ReadAll());
  std::vector<std::pair<std::string, Eigen::Vector3d>> centres;
  for (const auto& im : pkg.images) {
    const std::array<double, 3> c = featuredb::CameraCentre(im);
    centres.push_back({im.name, Eigen::Vector3d(c[0], c[1], c[2])});
  }
  HELIMAP_ASSIGN_OR_RETURN(sim::MapAlignment a, sim::AlignMapToTruth(truth, centres));
  return FrameError{a.scale, a.yaw_rad * 180.0 / M_PI, a.rms_m};
}

TEST_F(RealChain, OrbitalCheckCorrectsTheMapsGpsRegistrationOrLeavesItAlone) {
  // `mapbuilder check-orbital` on the tiled map (its ortho patches are the top-down view) against
  // the scene's orbital image, which carries the scene's geo origin: the map is put into the
  // orbital frame through lat/lon and the regions are compared (the GPS fit of a 4 m survey with
  // 0.5 m GPS noise leaves ~6 % scale and ~4 deg rotation). Since issue 14 a correction is kept
  // only where the corrected region passes and is applied to the whole map as one similarity:
  // when the check reports the map improved, the frame's scale and rotation error must shrink;
  // otherwise (measured here: 2 regions scored, none passes after ICP; exit 3) the map must come
  // out unchanged. Either way the cameras' RMS after the best similarity must not grow (it was
  // 4.2 mm -> 10 cm with the unverified corrections the check used to apply).
  const std::string& d = *dir_;
  const std::string s = d + "/scene";
  ASSERT_EQ(RunTool(Bin("tiler") + " build " + d + "/map.hmap --out " + d +
                        "/tiled_ortho.hmap --images " + s + "/aerial/images",
                    d + "/check.log"),
            0)
      << "see " << d << "/check.log";
  const int rc =
      RunTool(Bin("mapbuilder") + " check-orbital " + d + "/tiled_ortho.hmap --orbital " + s +
                  "/orbital/orbital.png --out " + d + "/checked.hmap --report " + d + "/check.json",
              d + "/check.log");
  ASSERT_TRUE(rc == 0 || rc == 3) << "exit " << rc << ", see " << d << "/check.log";
  auto log = ReadFileToString(d + "/check.log");
  ASSERT_TRUE(log.ok());
  EXPECT_NE(log->find("through geodetic coordinates"), std::string::npos) << *log;
  auto report_text = ReadFileToString(d + "/check.json");
  ASSERT_TRUE(report_text.ok());
  const nlohmann::json report = nlohmann::json::parse(*report_text, nullptr, false);
  ASSERT_TRUE(report.is_object()) << *report_text;
  EXPECT_EQ(rc == 0, report["verdict"] == "passed") << *report_text;
  ASSERT_EQ(RunTool(Bin("featuredb") + " verify " + d + "/checked.hmap", d + "/verify.log"), 0);
  auto before = FrameErrorOf(d + "/map.hmap", s);
  auto after = FrameErrorOf(d + "/checked.hmap", s);
  ASSERT_TRUE(before.ok()) << before.status().ToString();
  ASSERT_TRUE(after.ok()) << after.status().ToString();
  std::printf("map frame vs truth: scale %.4f -> %.4f, yaw %.2f -> %.2f deg, rms %.4f -> %.4f m\n",
              before->scale, after->scale, before->yaw_deg, after->yaw_deg, before->rms_m,
              after->rms_m);
  // The GPS registration error is there to find (else the test proves nothing) ...
  EXPECT_GT(std::abs(before->scale - 1.0), 0.02) << "scale " << before->scale;
  EXPECT_LE(after->rms_m, before->rms_m + 1e-4) << *log;
  if (report["improved"].get<bool>()) {
    // ... and a correction the check stands by removes most of it.
    EXPECT_LT(std::abs(after->scale - 1.0), 0.5 * std::abs(before->scale - 1.0)) << *log;
    EXPECT_LT(std::abs(after->yaw_deg), 0.5 * std::abs(before->yaw_deg)) << *log;
  } else if (!report["corrected"].get<bool>()) {
    EXPECT_NEAR(after->scale, before->scale, 1e-6) << *log;
    EXPECT_NEAR(after->yaw_deg, before->yaw_deg, 1e-4) << *log;
  }
  // The corrected map, re-tiled, still localizes the rover.
  ASSERT_EQ(RunTool(Bin("tiler") + " build " + d + "/checked.hmap --out " + d + "/final.hmap",
                    d + "/check.log"),
            0);
  auto loc = Open("final.hmap");
  ASSERT_TRUE(loc.ok()) << loc.status().ToString();
  auto frames = ListImages(s + "/rover/images");
  auto camera = ReadCameraJson(s + "/rover/cameras.json");
  ASSERT_TRUE(frames.ok() && camera.ok());
  int with_pose = 0;
  for (size_t k = 0; k < frames->size(); k += 4) {
    auto image = ReadImage((*frames)[k]);
    ASSERT_TRUE(image.ok());
    auto r = loc->LocalizeImage(*image, *camera, nullptr);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    with_pose += r->rover_pose ? 1 : 0;
  }
  EXPECT_GE(with_pose, 4);  // Of 6 frames.
}

}  // namespace
}  // namespace localizer
}  // namespace helimap
