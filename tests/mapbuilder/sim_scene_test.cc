// End to end on the simulator's small scene (sim::WriteScene in-process, real `colmap mapper`):
// the survey stills and the survey video of the same flight must both give a complete map whose
// camera centres match the simulator's truth after a similarity alignment; the video map must
// register as completely as the stills and be accurate to a few of its (coarser) pixels.
// Figures (seed 1): ctest -R mapbuilder/sim_scene -V prints them.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>

#include "colmap_io/model.h"
#include "mapbuilder/geo_registration.h"
#include "mapbuilder/pipeline.h"
#include "sim/scene.h"
#include "tests/skip_or_fail.h"

namespace helimap::mapbuilder {
namespace {
namespace fs = std::filesystem;

// Camera centres (world frame) by the first column of a simulator poses CSV
// (`name|frame,time_s,qw,qx,qy,qz,tx,ty,tz`, cam_from_world).
std::map<std::string, Eigen::Vector3d> ReadTruthCentres(const std::string& path) {
  std::map<std::string, Eigen::Vector3d> out;
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);  // Header.
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string key, cell;
    std::getline(ss, key, ',');
    double v[8];
    for (double& x : v) {
      std::getline(ss, cell, ',');
      x = std::stod(cell);
    }
    const Eigen::Quaterniond q(v[1], v[2], v[3], v[4]);
    out[key] = -(q.normalized().toRotationMatrix().transpose() * Eigen::Vector3d(v[5], v[6], v[7]));
  }
  return out;
}

// Quality of a built map against the truth.
struct MapQuality {
  int registered = 0;
  int offered = 0;
  double centre_rms_m = 0.0;  // After a least-squares similarity to the truth centres.
  double scale = 0.0;         // Of that similarity (1 when the map is metric and correct).
};

// Aligns the registered centres of `work`/model_georef to the truth; `truth_key` maps an image
// name of the model to the key of the truth CSV.
MapQuality Evaluate(const BuildReport& r, const std::map<std::string, Eigen::Vector3d>& truth,
                    const std::function<std::string(const std::string&)>& truth_key) {
  MapQuality q;
  q.registered = r.num_registered;
  q.offered = r.num_used_images;
  auto rec = colmap::ReadBinaryModel(r.work_dir + "/model_georef");
  EXPECT_TRUE(rec.ok()) << rec.status().ToString();
  if (!rec.ok()) return q;
  std::vector<Eigen::Vector3d> est, gt;
  for (const auto& [id, im] : rec->images) {
    auto it = truth.find(truth_key(im.name));
    EXPECT_NE(it, truth.end()) << "no truth pose for " << im.name;
    if (it == truth.end()) continue;
    const auto c = colmap::ImageCentre(im);
    est.push_back({c[0], c[1], c[2]});
    gt.push_back(it->second);
  }
  auto align = geo::EstimateSim3Umeyama(est, gt);
  EXPECT_TRUE(align.ok());
  if (!align.ok()) return q;
  double sum = 0;
  for (size_t i = 0; i < est.size(); ++i) sum += (align->Apply(est[i]) - gt[i]).squaredNorm();
  q.centre_rms_m = std::sqrt(sum / static_cast<double>(est.size()));
  q.scale = align->scale;
  return q;
}

// Builds the map of a scene's survey video with the map builder's defaults plus the small-frame
// settings the simulator's half-resolution video needs (harmless at full resolution: frames of
// 400 px and more are not enlarged).
Expected<BuildReport> BuildVideoMap(const std::string& video_path, const std::string& out) {
  BuildOptions video = DefaultBuildOptions();
  video.video_path = video_path;
  video.out_package = out;
  // The half-resolution frames have a quarter of the stills' area (256x192). At the default SURF
  // threshold (1000) they give ~240 features; detecting on 2x enlarged frames
  // (upsample_below_px) and lowering the threshold until 1500 are found (min_features) gives
  // ~1050 and halves the centre error.
  video.features.upsample_below_px = 400;
  video.features.min_features = 1500;
  return BuildMap(video);
}

MapQuality EvaluateVideo(const BuildReport& r, const std::string& scene_dir) {
  return Evaluate(r, ReadTruthCentres(scene_dir + "/aerial/video_poses.csv"),
                  [](const std::string& n) {
                    return std::to_string(std::stoi(n.substr(6, 6)));  // frame_000012 -> "12".
                  });
}

class SimScene : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (std::system("colmap help > /dev/null 2>&1") != 0) return;
    dir_ = new std::string(
        (fs::temp_directory_path() / ("helimap_mb_sim_" + std::to_string(::getpid()))).string());
    fs::remove_all(*dir_);
    auto o = sim::SceneOptions::FromPreset("small", sim::TerrainType::kRich, /*seed=*/1);
    ASSERT_TRUE(o.ok()) << o.status().ToString();
    o->write_rover_images = false;
    o->write_truth_images = false;
    auto s = sim::WriteScene(*o, *dir_);
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    ASSERT_FALSE(s->video_path.empty()) << "the small preset writes no video";
    video_path_ = new std::string(s->video_path);
  }
  static void TearDownTestSuite() {
    if (dir_ && !std::getenv("HELIMAP_KEEP_TEST_OUTPUT")) fs::remove_all(*dir_);
    delete dir_;
    delete video_path_;
    dir_ = nullptr;
    video_path_ = nullptr;
  }
  void SetUp() override {
    if (!dir_) HELIMAP_SKIP_OR_FAIL("colmap not installed");
  }
  static std::string* dir_;
  static std::string* video_path_;
};
std::string* SimScene::dir_ = nullptr;
std::string* SimScene::video_path_ = nullptr;

TEST_F(SimScene, StillsAndVideoBothGiveCompleteAccurateMaps) {
  // Stills: cameras.json and gps.csv are picked up from the scene's aerial/ folder.
  BuildOptions stills = DefaultBuildOptions();
  stills.images_dir = *dir_ + "/aerial/images";
  stills.out_package = *dir_ + "/stills.hmap";
  auto rs = BuildMap(stills);
  ASSERT_TRUE(rs.ok()) << rs.status().ToString();
  EXPECT_EQ(rs->georef_method, "gps-sim3");
  const MapQuality qs = Evaluate(*rs, ReadTruthCentres(*dir_ + "/aerial/poses.csv"),
                                 [](const std::string& n) { return n; });

  // Video: keyframes frame_NNNNNN.png, video_cameras.json and video_telemetry.csv beside it.
  auto rv = BuildVideoMap(*video_path_, *dir_ + "/video.hmap");
  ASSERT_TRUE(rv.ok()) << rv.status().ToString();
  EXPECT_EQ(rv->georef_method, "gps-sim3");
  const MapQuality qv = EvaluateVideo(*rv, *dir_);

  std::printf(
      "stills: %d/%d registered, centres %.4f m RMS, reprojection %.3f px, %lld landmarks, "
      "scale %.4f, GPS %.3f m\n",
      qs.registered, qs.offered, qs.centre_rms_m, rs->mean_reprojection_error_px, rs->num_landmarks,
      qs.scale, rs->gps_rms_horizontal_m);
  std::printf(
      "video:  %d/%d keyframes registered, centres %.4f m RMS, reprojection %.3f px, %lld "
      "landmarks, scale %.4f, GPS %.3f m\n",
      qv.registered, qv.offered, qv.centre_rms_m, rv->mean_reprojection_error_px, rv->num_landmarks,
      qv.scale, rv->gps_rms_horizontal_m);
  // Stills: all registered, centres to a centimetre at 3.5 m altitude.
  EXPECT_EQ(qs.registered, qs.offered);
  EXPECT_GE(qs.offered, 25);
  EXPECT_LT(qs.centre_rms_m, 0.01);
  EXPECT_LT(rs->mean_reprojection_error_px, 1.0);
  // Video (issue 5; simulator defaults: 4 frames/s, H.264 at CRF 18; keyframes at 90 % overlap,
  // spatial pairs by the telemetry): ~40 keyframes (one per 2 frames), the same registered
  // fraction (at most one keyframe lost), centres within 1.5 cm: measured 0.90 cm (seeds 1-3:
  // 0.90 / 1.15 / 0.97 cm; before, 1 frame/s at OpenCV's fixed CRF 23, 80 % overlap: 1.63 cm).
  // Stills/video ratio: the stills reach 0.42 / 0.41 / 0.28 cm, so the video map is 2.1-3.4x
  // worse in metres (was 3.9x) but 1.1-1.7x in pixels of each input's ground sampling distance
  // (1.75 vs 0.875 cm/px): at half the stills' resolution "the same quality" holds per pixel,
  // not in metres; at the stills' resolution it holds in metres (next test; docs/mapbuilder.md,
  // video map quality).
  EXPECT_GE(qv.offered, 30);
  EXPECT_GE(qv.registered, qv.offered - 1);
  EXPECT_LT(qv.centre_rms_m, 0.015);
  EXPECT_LT(rv->mean_reprojection_error_px, 0.75);
  // Both are metric through the GPS (sigma 0.5 m horizontally over a ~4 m survey): scale to 20 %.
  EXPECT_NEAR(qs.scale, 1.0, 0.2);
  EXPECT_NEAR(qv.scale, 1.0, 0.2);
}

TEST_F(SimScene, VideoAtTheStillsResolutionIsAsGoodAsTheStills) {
  // The same flight (seed 1: the same stills as the fixture's scene, whose map is 0.42 cm, 28/28)
  // with the video camera at the still camera's resolution (512x384): what remains of the gap
  // above is then the video's own cost (H.264 at CRF 18, keyframes picked from a stream). Measured
  // 0.46 cm and 44/44 (seed 2: 0.46 vs the stills' 0.41 cm, 45/45), 1.08-1.13x the stills.
  const std::string dir = *dir_ + "/full_resolution_video";
  auto o = sim::SceneOptions::FromPreset("small", sim::TerrainType::kRich, /*seed=*/1);
  ASSERT_TRUE(o.ok()) << o.status().ToString();
  o->video_scale = 1.0;
  o->write_aerial = false;  // The video only.
  o->write_rover_images = false;
  o->write_truth_images = false;
  auto scene = sim::WriteScene(*o, dir);
  ASSERT_TRUE(scene.ok()) << scene.status().ToString();
  ASSERT_FALSE(scene->video_path.empty());
  auto rv = BuildVideoMap(scene->video_path, dir + "/video.hmap");
  ASSERT_TRUE(rv.ok()) << rv.status().ToString();
  const MapQuality qv = EvaluateVideo(*rv, dir);
  std::printf(
      "full-resolution video: %d/%d keyframes registered, centres %.4f m RMS, reprojection "
      "%.3f px\n",
      qv.registered, qv.offered, qv.centre_rms_m, rv->mean_reprojection_error_px);
  EXPECT_GE(qv.offered, 30);
  EXPECT_GE(qv.registered, qv.offered - 1);
  // The stills' bar (centres < 1 cm, reprojection < 1 px, all registered) with a margin to spare,
  // and within 1.4x the stills' 0.42 cm.
  EXPECT_LT(qv.centre_rms_m, 1.4 * 0.0042);
  EXPECT_LT(rv->mean_reprojection_error_px, 0.7);
  EXPECT_NEAR(qv.scale, 1.0, 0.2);
}

}  // namespace
}  // namespace helimap::mapbuilder

namespace helimap::mapbuilder {
namespace {

// Issue 13: a lawnmower with a gap of three flight lines (at 2 m altitude the lines either side
// no longer overlap) splits COLMAP's mapper into two models. With an RTK-class GPS (1 cm
// horizontal, 2 cm vertical) the build places both by their GPS, merges them, and the one map's
// camera centres are within 2 cm of the truth. Measured (seed 1): 2 models of 24 images, 48/48
// in one map, centres 0.33 cm RMS (2.8 cm when each model is levelled by its own ground plane,
// the default for consumer GPS altitudes).
TEST(SimSceneGap, TwoModelsOfASplitSurveyBecomeOneMap) {
  if (std::system("colmap help > /dev/null 2>&1") != 0)
    HELIMAP_SKIP_OR_FAIL("colmap not installed");
  const std::string dir =
      (fs::temp_directory_path() / ("helimap_mb_gap_" + std::to_string(::getpid()))).string();
  fs::remove_all(dir);
  auto o = sim::SceneOptions::FromPreset("small", sim::TerrainType::kRich, /*seed=*/1);
  ASSERT_TRUE(o.ok()) << o.status().ToString();
  o->survey.altitude_m = 2.0;
  o->survey.gap_first_line = 2;
  o->survey.gap_lines = 3;
  o->survey.video_fps = 0;
  o->gps_sigma_horizontal_m = 0.01;
  o->gps_sigma_vertical_m = 0.02;
  o->write_rover_images = false;
  o->write_truth_images = false;
  ASSERT_TRUE(sim::WriteScene(*o, dir).ok());
  BuildOptions b = DefaultBuildOptions();
  b.images_dir = dir + "/aerial/images";
  b.out_package = dir + "/map.hmap";
  // RTK altitudes are as good as the positions: no levelling by the models' own ground planes
  // (--gps-vertical-weight 1), whose tilt over a 2 m wide block of rough terrain is ~0.5 deg.
  b.georef.vertical_weight = 1.0;
  auto r = BuildMap(b);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const MapQuality q = Evaluate(*r, ReadTruthCentres(dir + "/aerial/poses.csv"),
                                [](const std::string& n) { return n; });
  std::printf("gap: mapper models %d, merged %d, %d/%d registered, centres %.4f m RMS, %.3f px\n",
              r->num_models, r->completion.merged, q.registered, q.offered, q.centre_rms_m,
              r->mean_reprojection_error_px);
  EXPECT_GE(r->num_models, 2) << "the gap no longer splits the mapper: the test needs a wider one";
  EXPECT_TRUE(r->completion.merged);
  EXPECT_EQ(q.registered, q.offered);
  EXPECT_TRUE(r->complete);
  EXPECT_LT(q.centre_rms_m, 0.02);
  EXPECT_LT(r->mean_reprojection_error_px, 1.0);
  if (!std::getenv("HELIMAP_KEEP_TEST_OUTPUT")) fs::remove_all(dir);
}

}  // namespace
}  // namespace helimap::mapbuilder
