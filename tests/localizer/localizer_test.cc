// Integration: a small oracle package built from a synthetic textured ground plane seen by nadir
// aerial cameras with known poses (landmarks by ray casting to the plane), then a query from an
// oblique camera at a known pose.
#include "localizer/localizer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <opencv2/imgproc.hpp>
#include <random>

#include "featuredb/package_writer.h"
#include "features/feature_config.h"
#include "features/feature_extractor.h"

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
  EXPECT_LT(std::hypot(r->rover_pose->x_m - truth.x_m, r->rover_pose->y_m - truth.y_m), 0.3);
  EXPECT_LT(std::abs(WrapAngle(r->rover_pose->heading_rad - truth.heading_rad)), 0.02);
  // The likelihood peaks at the truth, not 3 m away.
  const auto lik = MakeLikelihood(*r, look, ObservationModelOptions());
  EXPECT_GT(lik(truth), 5.0 * lik({truth.x_m + 3.0, truth.y_m, truth.heading_rad}));
  // A prior disc far from the map searches nothing (a single tile still overlaps) or fails
  // honestly; a blank image is "not localized", not an error.
  auto blank = loc->LocalizeImage(cv::Mat(480, 640, CV_8UC1, cv::Scalar(90)), cam, nullptr);
  ASSERT_TRUE(blank.ok());
  EXPECT_FALSE(blank->localized);
  EXPECT_FALSE(blank->message.empty());
  EXPECT_FALSE(loc->LocalizeImage(cv::Mat(100, 100, CV_8UC1), cam, nullptr).ok());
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

}  // namespace
}  // namespace localizer
}  // namespace helimap
