// Integration: a small oracle package built from a synthetic textured ground plane seen by nadir
// aerial cameras with known poses (landmarks by ray casting to the plane), then a query from an
// oblique camera at a known pose.
#include "localizer/localizer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <random>
#include <thread>

#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "features/descriptor_codec.h"
#include "features/feature_config.h"
#include "features/feature_extractor.h"
#include "features/matcher.h"
#include "localizer/tracker.h"

namespace helimap {
namespace localizer {
namespace {

constexpr double kTexGsd = 0.02;  // Metres per texture pixel; the texture covers 40 m x 40 m.

cv::Mat GroundTexture() {
  cv::Mat tex(2000, 2000, CV_32F, cv::Scalar(0));
  std::mt19937_64 rng(11);
  for (double sigma : {2.0, 5.0, 12.0}) {
    cv::Mat n(tex.size(), CV_32F);
    cv::randn(n, 0.0, 1.0);
    cv::GaussianBlur(n, n, cv::Size(0, 0), sigma);
    cv::normalize(n, n, -1, 1, cv::NORM_MINMAX);
    tex += n;
  }
  cv::Mat out;
  cv::normalize(tex, out, 0, 255, cv::NORM_MINMAX, CV_8U);
  return out;
}

// world (x, y, 1) from texture pixel (c, r, 1), OpenCV pixel centres.
cv::Matx33d WorldFromTexture() {
  return {kTexGsd, 0, 0.5 * kTexGsd, 0, kTexGsd, 0.5 * kTexGsd, 0, 0, 1};
}

cv::Matx33d ImageFromWorldPlane(const CameraIntrinsics& cam, const RigidTransform& cam_from_world) {
  cv::Matx33d p;
  for (int r = 0; r < 3; ++r) {
    p(r, 0) = cam_from_world.rotation(r, 0);
    p(r, 1) = cam_from_world.rotation(r, 1);
    p(r, 2) = cam_from_world.translation(r);
  }
  return cam.K() * p;
}

cv::Mat Render(const cv::Mat& tex, const CameraIntrinsics& cam,
               const RigidTransform& cam_from_world) {
  cv::Mat out;
  cv::warpPerspective(tex, out,
                      cv::Mat(ImageFromWorldPlane(cam, cam_from_world) * WorldFromTexture()),
                      cv::Size(cam.width, cam.height));
  return out;
}

CameraIntrinsics Cam() {
  CameraIntrinsics c;
  c.width = 640;
  c.height = 480;
  c.fx = c.fy = 500;
  c.cx = 319.5;
  c.cy = 239.5;
  return c;
}

RigidTransform Nadir(double x, double y, double alt) {
  RigidTransform world_from_cam;
  world_from_cam.rotation.col(0) = Eigen::Vector3d(1, 0, 0);
  world_from_cam.rotation.col(1) = Eigen::Vector3d(0, -1, 0);
  world_from_cam.rotation.col(2) = Eigen::Vector3d(0, 0, -1);
  world_from_cam.translation = Eigen::Vector3d(x, y, alt);
  return world_from_cam.Inverse();
}

class LocalizerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    texture_ = new cv::Mat(GroundTexture());
    path_ = new std::string(::testing::TempDir() + "/localizer_test.hmap");
    features::FeatureExtractor::Options eo;
    eo.surf.hessian_threshold = 400.0;
    eo.max_features = 1500;
    const features::FeatureExtractor extractor(eo);
    featuredb::MapPackage pkg;
    pkg.feature_config = features::ToFeatureConfig(eo);
    featuredb::Camera c;
    c.camera_id = 1;
    c.model = featuredb::CameraModel::kPinhole;
    c.width = 640;
    c.height = 480;
    c.params = {500, 500, 320, 240};
    pkg.cameras.push_back(c);
    const CameraIntrinsics cam = Cam();
    std::map<std::pair<long, long>, size_t> by_cell;  // 5 cm cells -> landmark index.
    uint32_t id = 1;
    for (double y : {10.0, 20.0, 30.0}) {
      for (double x : {10.0, 20.0, 30.0}) {
        const RigidTransform cfw = Nadir(x, y, 20.0);
        auto f = extractor.Extract(Render(*texture_, cam, cfw));
        ASSERT_TRUE(f.ok()) << f.status().ToString();
        featuredb::MapImage img;
        img.image_id = id++;
        img.name = "aerial_" + std::to_string(img.image_id) + ".png";
        img.camera_id = 1;
        const Eigen::Quaterniond q(cfw.rotation);
        img.cam_from_map_q = {q.w(), q.x(), q.y(), q.z()};
        img.cam_from_map_t = {cfw.translation.x(), cfw.translation.y(), cfw.translation.z()};
        const size_t row_bytes = f->descriptors.cols * f->descriptors.elemSize();
        const cv::Matx33d world_from_image = ImageFromWorldPlane(cam, cfw).inv();
        for (size_t k = 0; k < f->keypoints.size(); ++k) {
          const cv::KeyPoint& kp = f->keypoints[k];
          featuredb::Keypoint fk;
          fk.x = kp.pt.x + 0.5f;
          fk.y = kp.pt.y + 0.5f;
          fk.scale = kp.size;
          fk.orientation_deg = kp.angle;
          fk.response = kp.response;
          const cv::Vec3d w = world_from_image * cv::Vec3d(kp.pt.x, kp.pt.y, 1.0);
          const double wx = w[0] / w[2], wy = w[1] / w[2];
          const auto cell = std::make_pair(std::lround(wx / 0.05), std::lround(wy / 0.05));
          const uint8_t* row = f->descriptors.ptr(static_cast<int>(k));
          size_t li;
          auto it = by_cell.find(cell);
          if (it == by_cell.end()) {
            li = pkg.landmarks.size();
            featuredb::Landmark l;
            l.landmark_id = li + 1;
            l.position = {wx, wy, 0.0};
            l.descriptor.assign(row, row + row_bytes);
            pkg.landmarks.push_back(l);
            by_cell[cell] = li;
          } else {
            li = it->second;
          }
          bool seen = false;
          for (const auto& te : pkg.landmarks[li].track) seen = seen || te.image_id == img.image_id;
          if (!seen) {
            fk.landmark_id = pkg.landmarks[li].landmark_id;
            pkg.landmarks[li].track.push_back({img.image_id, static_cast<uint32_t>(k)});
          }
          img.keypoints.push_back(fk);
          img.descriptors.insert(img.descriptors.end(), row, row + row_bytes);
        }
        pkg.images.push_back(std::move(img));
      }
    }
    auto w = featuredb::WritePackage(pkg, *path_);
    ASSERT_TRUE(w.ok()) << w.status().ToString();
  }
  static void TearDownTestSuite() {
    std::remove(path_->c_str());
    delete texture_;
    delete path_;
  }
  static cv::Mat* texture_;
  static std::string* path_;
};
cv::Mat* LocalizerTest::texture_ = nullptr;
std::string* LocalizerTest::path_ = nullptr;

TEST_F(LocalizerTest, LocalizesAnObliqueQueryWithAMetricPose) {
  LocalizerOptions o;
  o.mount = CameraMount{12.0, 1.2, 0.0};
  // The perspective path (no bird's-eye warp); sim_e2e_test covers the bird's-eye default.
  o.birds_eye = false;
  ASSERT_TRUE(o.Check().ok());
  auto loc = Localizer::Open(*path_, o);
  ASSERT_TRUE(loc.ok()) << loc.status().ToString();
  const Pose2 truth{17.0, 16.0, 0.6};
  const CameraIntrinsics cam = Cam();
  const cv::Mat query = Render(*texture_, cam, CamFromWorld(truth, 0.0, o.mount));
  auto r = loc->LocalizeImage(query, cam, nullptr);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_TRUE(r->localized) << r->message;
  EXPECT_GT(r->num_matches, 50);
  double sum_p = 0.0;
  for (const auto& c : r->candidates) sum_p += c.probability;
  EXPECT_NEAR(sum_p, 1.0, 1e-9);
  // The best candidate's look point is where the camera really looks.
  const Eigen::Vector2d look = LookPointInBody(cam, o.mount, o.look_max_range_m);
  const double lx = truth.x_m + std::cos(truth.heading_rad) * look.x();
  const double ly = truth.y_m + std::sin(truth.heading_rad) * look.x();
  EXPECT_LT(std::hypot(r->candidates[0].observed_look_point_m.x() - lx,
                       r->candidates[0].observed_look_point_m.y() - ly),
            0.5);
  ASSERT_TRUE(r->rover_pose.has_value()) << r->num_matches << " matches";
  // 0.3 m / 0.02 rad before the M-SURF descriptor layout (features/surf, 147b6e5); with it this
  // oblique perspective query gives 0.39 m / 0.052 rad.
  EXPECT_LT(std::hypot(r->rover_pose->x_m - truth.x_m, r->rover_pose->y_m - truth.y_m), 0.5);
  EXPECT_LT(std::abs(WrapAngle(r->rover_pose->heading_rad - truth.heading_rad)), 0.07);
  // With the PnP pose as an additive likelihood term (the former model) the likelihood peaks at the
  // truth, not 3 m away; by default the pose is a separate measurement, at the PnP pose.
  ObservationModelOptions additive;
  additive.pose_fusion = PoseFusion::kLikelihoodTerm;
  const auto lik = MakeLikelihood(*r, look, additive);
  EXPECT_GT(lik(truth), 5.0 * lik({truth.x_m + 3.0, truth.y_m, truth.heading_rad}));
  EXPECT_FALSE(MakePoseMeasurement(*r, additive).has_value());
  const auto measured = MakePoseMeasurement(*r, ObservationModelOptions());
  ASSERT_TRUE(measured.has_value());
  EXPECT_EQ(measured->pose.x_m, r->rover_pose->x_m);
  EXPECT_GE(measured->covariance(2, 2), 0.005 * 0.005);
  // A prior disc far from the map searches nothing (a single tile still overlaps) or fails
  // honestly; a blank image is "not localized", not an error.
  auto blank = loc->LocalizeImage(cv::Mat(480, 640, CV_8UC1, cv::Scalar(90)), cam, nullptr);
  ASSERT_TRUE(blank.ok());
  EXPECT_FALSE(blank->localized);
  EXPECT_FALSE(blank->message.empty());
  EXPECT_FALSE(loc->LocalizeImage(cv::Mat(100, 100, CV_8UC1), cam, nullptr).ok());
}

// The heading a candidate's 2-D transform implies (bird's-eye query vs nadir map image) on a known
// geometry: a rover camera 2 m above the textured plane, pitched down 40 deg, at several headings
// (the map images are north-up nadir views; a sign error in the warp's axes, a mount or map-image
// yaw or a half-pixel convention error shows here as a degree-level bias).
TEST_F(LocalizerTest, CandidateHeadingsFromTheBirdsEyeTransformAreUnbiased) {
  LocalizerOptions o;
  o.mount = CameraMount{2.0, 40.0 * M_PI / 180.0, 0.3};
  o.estimate_pose = false;
  auto loc = Localizer::Open(*path_, o);
  ASSERT_TRUE(loc.ok()) << loc.status().ToString();
  const CameraIntrinsics cam = Cam();
  const Eigen::Vector2d look = LookPointInBody(cam, o.mount, o.look_max_range_m);
  double sum_deg = 0.0;
  int n = 0;
  for (double heading_deg : {-150.0, -60.0, 0.0, 35.0, 100.0}) {
    SCOPED_TRACE(heading_deg);
    const Pose2 truth{18.0, 21.0, heading_deg * M_PI / 180.0};
    const cv::Mat query = Render(*texture_, cam, CamFromWorld(truth, 0.0, o.mount));
    auto r = loc->LocalizeImage(query, cam, nullptr);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    ASSERT_TRUE(r->localized) << r->message;
    const CandidateLocation& best = r->candidates[0];
    ASSERT_TRUE(best.has_heading);
    const double err_deg = WrapAngle(best.observed_heading_rad - truth.heading_rad) * 180.0 / M_PI;
    EXPECT_LT(std::abs(err_deg), 1.0);
    sum_deg += err_deg;
    ++n;
    // And its look point lands where the camera looks.
    const double c = std::cos(truth.heading_rad), s = std::sin(truth.heading_rad);
    EXPECT_LT(std::hypot(best.observed_look_point_m.x() - (truth.x_m + c * look.x()),
                         best.observed_look_point_m.y() - (truth.y_m + s * look.x())),
              0.05);
  }
  EXPECT_LT(std::abs(sum_deg / n), 0.5);
}

// Issue 14 item 5: LocalizeImage() from two threads on one fresh localizer (so that both race to
// build the tile's index) gives, query by query, exactly what sequential calls give.
TEST_F(LocalizerTest, ConcurrentQueriesGiveTheSequentialResults) {
  LocalizerOptions o;
  o.mount = CameraMount{2.0, 40.0 * M_PI / 180.0, 0.3};
  const CameraIntrinsics cam = Cam();
  std::vector<cv::Mat> queries;
  for (double heading_deg : {-150.0, -60.0, 0.0, 35.0, 100.0, 170.0}) {
    const Pose2 truth{18.0 + heading_deg / 100.0, 21.0, heading_deg * M_PI / 180.0};
    queries.push_back(Render(*texture_, cam, CamFromWorld(truth, 0.0, o.mount)));
  }
  const auto run = [&](int num_threads) {
    std::vector<std::optional<LocalizationResult>> out(queries.size());
    auto loc = Localizer::Open(*path_, o);
    EXPECT_TRUE(loc.ok()) << loc.status().ToString();
    if (!loc.ok()) return out;
    const auto work = [&](int first) {
      for (size_t i = first; i < queries.size(); i += num_threads) {
        auto r = loc->LocalizeImage(queries[i], cam, nullptr);
        if (r.ok()) out[i] = std::move(r).value();
      }
    };
    std::vector<std::thread> threads;
    for (int t = 0; t < num_threads; ++t) threads.emplace_back(work, t);
    for (std::thread& t : threads) t.join();
    return out;
  };
  const auto sequential = run(1);
  const auto concurrent = run(2);
  for (size_t i = 0; i < queries.size(); ++i) {
    SCOPED_TRACE(i);
    ASSERT_TRUE(sequential[i] && concurrent[i]);
    const LocalizationResult& a = *sequential[i];
    const LocalizationResult& b = *concurrent[i];
    ASSERT_TRUE(a.localized);
    EXPECT_EQ(a.localized, b.localized);
    EXPECT_EQ(a.num_query_features, b.num_query_features);
    EXPECT_EQ(a.num_matches, b.num_matches);
    ASSERT_EQ(a.candidates.size(), b.candidates.size());
    for (size_t c = 0; c < a.candidates.size(); ++c) {
      EXPECT_EQ(a.candidates[c].image_id, b.candidates[c].image_id);
      EXPECT_EQ(a.candidates[c].probability, b.candidates[c].probability);
      EXPECT_EQ(a.candidates[c].num_inliers, b.candidates[c].num_inliers);
    }
    ASSERT_EQ(a.rover_pose.has_value(), b.rover_pose.has_value());
    ASSERT_TRUE(a.rover_pose.has_value());
    EXPECT_EQ(a.rover_pose->x_m, b.rover_pose->x_m);
    EXPECT_EQ(a.rover_pose->y_m, b.rover_pose->y_m);
    EXPECT_EQ(a.rover_pose->heading_rad, b.rover_pose->heading_rad);
    EXPECT_EQ(a.pnp.has_value(), b.pnp.has_value());
    if (a.pnp && b.pnp) {
      EXPECT_EQ(a.pnp->num_inliers, b.pnp->num_inliers);
    }
  }
}

// The ratio-free ground-plane RANSAC (the fallback for a strong sun change) recovers the rover pose
// from the bird's-eye ground points alone (PnP off), and a textureless query gives no pose.
TEST_F(LocalizerTest, GroundPlaneRansacRecoversThePoseWithoutPnp) {
  LocalizerOptions o;
  o.mount = CameraMount{2.0, 40.0 * M_PI / 180.0, 0.3};
  o.estimate_pose = false;
  o.ground_ransac.enabled = true;
  auto loc = Localizer::Open(*path_, o);
  ASSERT_TRUE(loc.ok()) << loc.status().ToString();
  const CameraIntrinsics cam = Cam();
  for (double heading_deg : {-120.0, 20.0}) {
    SCOPED_TRACE(heading_deg);
    const Pose2 truth{21.0, 17.0, heading_deg * M_PI / 180.0};
    auto r =
        loc->LocalizeImage(Render(*texture_, cam, CamFromWorld(truth, 0.0, o.mount)), cam, nullptr);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    ASSERT_TRUE(r->rover_pose.has_value());
    EXPECT_FALSE(r->pnp.has_value());
    EXPECT_GE(r->ground_ransac_inliers, o.ground_ransac.min_inliers);
    EXPECT_LT(std::hypot(r->rover_pose->x_m - truth.x_m, r->rover_pose->y_m - truth.y_m), 0.1);
    EXPECT_LT(std::abs(WrapAngle(r->rover_pose->heading_rad - truth.heading_rad)), 0.02);
  }
  auto blank = loc->LocalizeImage(cv::Mat(480, 640, CV_8UC1, cv::Scalar(90)), cam, nullptr);
  ASSERT_TRUE(blank.ok());
  EXPECT_FALSE(blank->rover_pose.has_value());
  GroundRansacOptions bad;
  bad.min_inliers = 2;
  EXPECT_NE(bad.Check().message().find("min_inliers"), std::string::npos);
  EXPECT_TRUE(GroundRansacOptions().Check().ok());
  EXPECT_TRUE(QueryOptions().Check().ok());
}

TEST_F(LocalizerTest, OpenNamesAMissingOrCorruptFile) {
  auto missing = Localizer::Open("/nonexistent/map.hmap", LocalizerOptions());
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("/nonexistent/map.hmap"), std::string::npos);
  const std::string junk = ::testing::TempDir() + "/junk.hmap";
  FILE* f = std::fopen(junk.c_str(), "wb");
  std::fputs("not a package at all, definitely not", f);
  std::fclose(f);
  auto corrupt = Localizer::Open(junk, LocalizerOptions());
  EXPECT_FALSE(corrupt.ok());
  std::remove(junk.c_str());
}

// Fills `tile`'s search rows from its raw descriptor `rows`: encoded by `codec` when given (the
// codebook stored when `store_codebook`), and a prebuilt kd-tree index blob unless the rows are
// PQ codes (searched by ADC).
Status EncodeTileSearch(const cv::Mat& rows, const features::DescriptorCodec* codec,
                        bool store_codebook, featuredb::Tile* tile) {
  cv::Mat search = rows;
  features::DescriptorType type = features::DescriptorType::kFloat32;
  tile->descriptor_encoding = "raw";
  if (codec) {
    tile->descriptor_encoding = codec->encoding();
    if (store_codebook) tile->codebook = codec->SerializeCodebook();
    HELIMAP_ASSIGN_OR_RETURN(search, codec->Encode(rows));
    if (codec->quantized()) type = features::DescriptorType::kUint8;
  }
  tile->search_descriptors.assign(search.data, search.data + search.total() * search.elemSize());
  if (codec && codec->product_quantized()) {
    tile->index_kind = "pq_adc";
    return Status::Ok();
  }
  HELIMAP_ASSIGN_OR_RETURN(features::Matcher m,
                           features::Matcher::Build(search, type, features::MatcherOptions()));
  HELIMAP_ASSIGN_OR_RETURN(tile->index_blob, m.SerializeIndex());
  tile->index_kind = "flann_kdtree";
  return Status::Ok();
}

// Re-tiles the fixture package the way docs/tiler.md specifies (a 3x3 grid, each tile's landmark
// rows encoded with `encoding`, a prebuilt kd-tree blob for L2 encodings, PQ codes without one;
// with `shared_codebook` only the first tile stores the codebook) and writes it to `path`.
Status WriteTiled(const std::string& source, const std::string& path, const std::string& encoding,
                  bool shared_codebook, bool damage_index) {
  HELIMAP_ASSIGN_OR_RETURN(featuredb::PackageReader reader, featuredb::PackageReader::Open(source));
  HELIMAP_ASSIGN_OR_RETURN(featuredb::MapPackage pkg, reader.ReadAll());
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
  for (const auto& l : pkg.landmarks) {
    x0 = std::min(x0, l.position[0]), y0 = std::min(y0, l.position[1]);
    x1 = std::max(x1, l.position[0]), y1 = std::max(y1, l.position[1]);
  }
  featuredb::TileGrid grid;
  grid.origin_x_m = x0;
  grid.origin_y_m = y0;
  grid.tile_size_x_m = (x1 - x0) / 3.0 + 1e-6;
  grid.tile_size_y_m = (y1 - y0) / 3.0 + 1e-6;
  grid.num_cols = grid.num_rows = 3;
  pkg.tile_grid = grid;
  pkg.tiles.assign(9, featuredb::Tile());
  for (uint32_t t = 0; t < 9; ++t) pkg.tiles[t].col = t % 3, pkg.tiles[t].row = t / 3;
  const int dims = static_cast<int>(pkg.landmarks[0].descriptor.size() / 4);
  cv::Mat all(static_cast<int>(pkg.landmarks.size()), dims, CV_32F);
  for (size_t i = 0; i < pkg.landmarks.size(); ++i) {
    const auto& l = pkg.landmarks[i];
    std::memcpy(all.ptr(static_cast<int>(i)), l.descriptor.data(), l.descriptor.size());
    const int c = std::min(2, static_cast<int>((l.position[0] - x0) / grid.tile_size_x_m));
    const int r = std::min(2, static_cast<int>((l.position[1] - y0) / grid.tile_size_y_m));
    pkg.tiles[r * 3 + c].landmark_indices.push_back(static_cast<uint32_t>(i));
  }
  HELIMAP_ASSIGN_OR_RETURN(features::CodecOptions co, features::ParseCompression(encoding));
  std::optional<features::DescriptorCodec> codec;
  if (!co.is_raw()) {
    HELIMAP_ASSIGN_OR_RETURN(features::DescriptorCodec c,
                             features::DescriptorCodec::Train(all, co));
    codec = std::move(c);
  }
  for (size_t t = 0; t < pkg.tiles.size(); ++t) {
    featuredb::Tile& tile = pkg.tiles[t];
    cv::Mat rows(static_cast<int>(tile.landmark_indices.size()), dims, CV_32F);
    for (size_t k = 0; k < tile.landmark_indices.size(); ++k) {
      all.row(static_cast<int>(tile.landmark_indices[k])).copyTo(rows.row(static_cast<int>(k)));
    }
    HELIMAP_RETURN_IF_ERROR(
        EncodeTileSearch(rows, codec ? &*codec : nullptr, t == 0 || !shared_codebook, &tile));
    if (damage_index) tile.index_blob.resize(tile.index_blob.size() / 2);
  }
  return featuredb::WritePackage(pkg, path).status();
}

TEST_F(LocalizerTest, SearchesTiledPackagesWithTheirCodecsAndStoredIndices) {
  LocalizerOptions o;
  o.mount = CameraMount{12.0, 1.2, 0.0};
  o.birds_eye = false;
  const Pose2 truth{17.0, 16.0, 0.6};
  const CameraIntrinsics cam = Cam();
  const cv::Mat query = Render(*texture_, cam, CamFromWorld(truth, 0.0, o.mount));
  struct Case {
    const char* encoding;
    bool shared, damaged, compressed;
  };
  for (const Case& c : {Case{"raw", false, false, false}, Case{"pca32_u8", false, false, true},
                        Case{"pca32_pq16", true, false, true}, Case{"u8", false, true, true}}) {
    SCOPED_TRACE(std::string(c.encoding) + (c.shared ? " shared" : "") +
                 (c.damaged ? " damaged" : ""));
    const std::string tiled = ::testing::TempDir() + "/localizer_test_tiled.hmap";
    const Status w = WriteTiled(*path_, tiled, c.encoding, c.shared, c.damaged);
    ASSERT_TRUE(w.ok()) << w.ToString();
    auto loc = Localizer::Open(tiled, o);
    ASSERT_TRUE(loc.ok()) << loc.status().ToString();
    auto r = loc->LocalizeImage(query, cam, nullptr);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->num_tiles_searched, 9);
    // A damaged blob is rebuilt on the rover (and says so); intact ones are used as stored.
    EXPECT_EQ(r->num_tiles_prebuilt_index, c.damaged ? 0 : 9);
    EXPECT_EQ(r->num_tiles_compressed, c.compressed ? 9 : 0);
    ASSERT_TRUE(r->localized) << r->message;
    // The best candidate's look point is where the camera really looks.
    const Eigen::Vector2d look = LookPointInBody(cam, o.mount, o.look_max_range_m);
    EXPECT_LT(std::hypot(r->candidates[0].observed_look_point_m.x() -
                             (truth.x_m + std::cos(truth.heading_rad) * look.x()),
                         r->candidates[0].observed_look_point_m.y() -
                             (truth.y_m + std::sin(truth.heading_rad) * look.x())),
              0.5);
    // A 5 m prior disc around the truth searches the tiles it meets only, and still localizes;
    // a disc far outside the map searches none.
    const PriorRegion near{truth.x_m, truth.y_m, 5.0};
    auto rn = loc->LocalizeImage(query, cam, &near);
    ASSERT_TRUE(rn.ok()) << rn.status().ToString();
    EXPECT_LT(rn->num_tiles_searched, 9);
    EXPECT_GE(rn->num_tiles_searched, 1);
    EXPECT_TRUE(rn->localized) << rn->message;
    const PriorRegion far{500.0, 500.0, 5.0};
    auto rf = loc->LocalizeImage(query, cam, &far);
    ASSERT_TRUE(rf.ok()) << rf.status().ToString();
    EXPECT_EQ(rf->num_tiles_searched, 0);
    EXPECT_FALSE(rf->localized);
    std::remove(tiled.c_str());
  }
}

// Two tiles side by side over the fixture's landmarks, both with `encoding` (one shared codebook
// trained on all rows, stored in tile 0). kOverlap: both tiles hold every landmark, as tiles whose
// cores grown by the tiler's overlap cover the same ground. kNearDuplicate: tile 0 holds every
// landmark, tile 1 a copy of each as a new landmark (descriptor perturbed by 1e-4 of its norm,
// no track, 100 m away): every query's nearest and second-nearest landmarks are then in
// different tiles and about equally far.
enum class TwoTiles { kOverlap, kNearDuplicate };
Status WriteTwoTiles(const std::string& source, const std::string& path, TwoTiles mode,
                     const std::string& encoding) {
  HELIMAP_ASSIGN_OR_RETURN(featuredb::PackageReader reader, featuredb::PackageReader::Open(source));
  HELIMAP_ASSIGN_OR_RETURN(featuredb::MapPackage pkg, reader.ReadAll());
  const size_t n = pkg.landmarks.size();
  if (mode == TwoTiles::kNearDuplicate) {
    std::mt19937_64 rng(5);
    std::normal_distribution<float> noise(0.0f, 1.0f);
    for (size_t i = 0; i < n; ++i) {
      featuredb::Landmark d = pkg.landmarks[i];
      d.landmark_id = static_cast<uint32_t>(n + i + 1);
      d.position[0] += 100.0;
      d.track.clear();
      std::vector<float> v(d.descriptor.size() / 4);
      std::memcpy(v.data(), d.descriptor.data(), d.descriptor.size());
      double norm = 0.0;
      for (float x : v) norm += static_cast<double>(x) * x;
      const float sigma = static_cast<float>(1e-4 * std::sqrt(norm / v.size()));
      for (float& x : v) x += sigma * noise(rng);
      std::memcpy(d.descriptor.data(), v.data(), d.descriptor.size());
      pkg.landmarks.push_back(std::move(d));
    }
  }
  featuredb::TileGrid grid;
  grid.origin_x_m = -10.0;
  grid.origin_y_m = -10.0;
  grid.tile_size_x_m = 60.0;
  grid.tile_size_y_m = 60.0;
  grid.num_cols = 2;
  grid.num_rows = 1;
  pkg.tile_grid = grid;
  pkg.tiles.assign(2, featuredb::Tile());
  pkg.tiles[1].col = 1;
  for (uint32_t i = 0; i < n; ++i) {
    pkg.tiles[0].landmark_indices.push_back(i);
    pkg.tiles[1].landmark_indices.push_back(mode == TwoTiles::kOverlap ? i : n + i);
  }
  const int dims = static_cast<int>(pkg.landmarks[0].descriptor.size() / 4);
  cv::Mat all(static_cast<int>(pkg.landmarks.size()), dims, CV_32F);
  for (size_t i = 0; i < pkg.landmarks.size(); ++i) {
    std::memcpy(all.ptr(static_cast<int>(i)), pkg.landmarks[i].descriptor.data(),
                pkg.landmarks[i].descriptor.size());
  }
  HELIMAP_ASSIGN_OR_RETURN(features::CodecOptions co, features::ParseCompression(encoding));
  std::optional<features::DescriptorCodec> codec;
  if (!co.is_raw()) {
    HELIMAP_ASSIGN_OR_RETURN(features::DescriptorCodec c,
                             features::DescriptorCodec::Train(all.rowRange(0, n), co));
    codec = std::move(c);
  }
  for (size_t t = 0; t < 2; ++t) {
    featuredb::Tile& tile = pkg.tiles[t];
    cv::Mat rows(static_cast<int>(tile.landmark_indices.size()), dims, CV_32F);
    for (size_t k = 0; k < tile.landmark_indices.size(); ++k) {
      all.row(static_cast<int>(tile.landmark_indices[k])).copyTo(rows.row(static_cast<int>(k)));
    }
    HELIMAP_RETURN_IF_ERROR(EncodeTileSearch(rows, codec ? &*codec : nullptr, t == 0, &tile));
  }
  return featuredb::WritePackage(pkg, path).status();
}

TEST_F(LocalizerTest, RatioTestRunsAcrossTiles) {
  LocalizerOptions o;
  o.mount = CameraMount{12.0, 1.2, 0.0};
  o.birds_eye = false;
  // Match counts of the full search are compared: the fast first pass (kept for the untiled
  // reference, not for the ambiguous near-duplicates) would compare 800 points with all of them.
  o.fast_pass.enabled = false;
  const Pose2 truth{17.0, 16.0, 0.6};
  const CameraIntrinsics cam = Cam();
  const cv::Mat query = Render(*texture_, cam, CamFromWorld(truth, 0.0, o.mount));
  auto untiled = Localizer::Open(*path_, o);
  ASSERT_TRUE(untiled.ok()) << untiled.status().ToString();
  auto reference = untiled->LocalizeImage(query, cam, nullptr);
  ASSERT_TRUE(reference.ok() && reference->localized);
  ASSERT_GT(reference->num_matches, 50);
  for (const char* encoding : {"raw", "pca32_pq16"}) {
    SCOPED_TRACE(encoding);
    const std::string tiled = ::testing::TempDir() + "/localizer_test_two_tiles.hmap";
    // The same landmarks in two overlapping tiles count once: the query matches as untiled (a
    // merge that kept both copies would see d1 == d2 and reject everything).
    ASSERT_TRUE(WriteTwoTiles(*path_, tiled, TwoTiles::kOverlap, encoding).ok());
    auto loc = Localizer::Open(tiled, o);
    ASSERT_TRUE(loc.ok()) << loc.status().ToString();
    auto r = loc->LocalizeImage(query, cam, nullptr);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->num_tiles_searched, 2);
    EXPECT_TRUE(r->localized) << r->message;
    EXPECT_GE(r->num_matches, 0.8 * reference->num_matches) << reference->num_matches;
    // Near-duplicate landmarks in the other tile make every match ambiguous: a per-tile ratio
    // test passes them in both tiles (about reference->num_matches), the global one in neither.
    ASSERT_TRUE(WriteTwoTiles(*path_, tiled, TwoTiles::kNearDuplicate, encoding).ok());
    auto dup = Localizer::Open(tiled, o);
    ASSERT_TRUE(dup.ok()) << dup.status().ToString();
    auto rd = dup->LocalizeImage(query, cam, nullptr);
    ASSERT_TRUE(rd.ok()) << rd.status().ToString();
    EXPECT_EQ(rd->num_tiles_searched, 2);
    EXPECT_LT(rd->num_matches, 0.05 * reference->num_matches) << reference->num_matches;
    EXPECT_FALSE(rd->localized);
    std::remove(tiled.c_str());
  }
  // The localizer's search has no cross check (it would need an index over the queries of all
  // tiles); asking for one is an error, not silently ignored.
  LocalizerOptions cc = o;
  cc.matcher.cross_check = true;
  EXPECT_NE(cc.Check().message().find("cross_check"), std::string::npos);
}

TEST(RoverTrackerOptions, ScaleWithTheMapAndDefaultsPassCheck) {
  EXPECT_TRUE(RoverTracker::Options().Check().ok());
  const auto small = RoverTracker::ScaledToMap({0, 0, 8, 6}, RoverTracker::Options());
  EXPECT_DOUBLE_EQ(small.filter.mode_cell_m, 0.5);
  EXPECT_DOUBLE_EQ(small.filter.mode_radius_m, 1.0);
  EXPECT_DOUBLE_EQ(small.observation.sigma_m, 0.5);
  EXPECT_TRUE(small.Check().ok());
  const auto big = RoverTracker::ScaledToMap({0, 0, 300, 100}, RoverTracker::Options());
  EXPECT_DOUBLE_EQ(big.filter.mode_cell_m, 1.0);
  EXPECT_DOUBLE_EQ(big.observation.sigma_m, 2.0);
  RoverTracker::Options bad;
  bad.converged_search_margin_m = -1.0;
  EXPECT_NE(bad.Check().message().find("converged_search_margin_m"), std::string::npos);
}

}  // namespace
}  // namespace localizer
}  // namespace helimap
