#include "localizer/geometry.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>

#include "localizer/pnp.h"

namespace helimap {
namespace localizer {
namespace {

constexpr double kPi = 3.14159265358979323846;

CameraIntrinsics TestCamera() {
  CameraIntrinsics c;
  c.width = 640;
  c.height = 480;
  c.fx = c.fy = 500.0;
  c.cx = 319.5;
  c.cy = 239.5;
  return c;
}

cv::Point2d Project(const CameraIntrinsics& cam, const RigidTransform& cam_from_world,
                    const Eigen::Vector3d& x) {
  const Eigen::Vector3d p = cam_from_world * x;
  return {cam.fx * p.x() / p.z() + cam.cx, cam.fy * p.y() / p.z() + cam.cy};
}

TEST(Geometry, FromColmapShiftsThePrincipalPoint) {
  auto c = CameraIntrinsics::FromColmap("OPENCV", 640, 480, {500, 510, 320, 240, 0.1, 0, 0, 0});
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_DOUBLE_EQ(c->cx, 319.5);
  EXPECT_DOUBLE_EQ(c->fy, 510.0);
  EXPECT_TRUE(c->HasDistortion());
  EXPECT_FALSE(CameraIntrinsics::FromColmap("OPENCV", 640, 480, {500, 320}).ok());
  EXPECT_EQ(CameraIntrinsics::FromColmap("FOV", 640, 480, {1, 2, 3, 4, 5}).status().code(),
            StatusCode::kUnsupported);
  const CameraIntrinsics half = c->Scaled(320, 240);
  EXPECT_DOUBLE_EQ(half.cx, 159.5);
  EXPECT_DOUBLE_EQ(half.fx, 250.0);
}

TEST(Geometry, CameraPoseOfARoverRoundTrips) {
  const CameraMount mount{1.5, 0.5, 0.3};
  const Pose2 pose{12.0, -4.0, 2.2};
  const RigidTransform cam_from_world = CamFromWorld(pose, 3.0, mount);
  // The camera centre is height_m above the ground, forward_m ahead.
  const Eigen::Vector3d c = cam_from_world.Inverse().translation;
  EXPECT_NEAR(c.z(), 4.5, 1e-12);
  EXPECT_NEAR(c.x(), 12.0 + 0.3 * std::cos(2.2), 1e-12);
  // The optical axis points along the heading, pitched down.
  const Eigen::Vector3d axis = cam_from_world.rotation.transpose().col(2);
  EXPECT_NEAR(std::atan2(axis.y(), axis.x()), 2.2, 1e-12);
  EXPECT_NEAR(std::asin(-axis.z()), 0.5, 1e-12);
  // Image "down" is world down-ish (no roll): the camera x axis is horizontal.
  EXPECT_NEAR(cam_from_world.rotation.transpose().col(0).z(), 0.0, 1e-12);
  const Pose2 back = RoverPoseFromCamera(cam_from_world, mount);
  EXPECT_NEAR(back.x_m, pose.x_m, 1e-12);
  EXPECT_NEAR(back.y_m, pose.y_m, 1e-12);
  EXPECT_NEAR(back.heading_rad, pose.heading_rad, 1e-12);
}

TEST(Geometry, GroundHomographyMatchesProjection) {
  const CameraIntrinsics cam = TestCamera();
  const CameraMount mount{1.2, 0.6, 0.0};
  const cv::Matx33d h = ImageFromGround(cam, mount);
  const RigidTransform cam_from_world = CamFromWorld({0, 0, 0}, 0.0, mount);
  for (const auto& [x, y] : {std::pair{3.0, 0.0}, {5.0, 1.5}, {2.0, -1.0}}) {
    const cv::Vec3d q = h * cv::Vec3d(x, y, 1.0);
    const cv::Point2d p = Project(cam, cam_from_world, {x, y, 0.0});
    EXPECT_NEAR(q[0] / q[2], p.x, 1e-9);
    EXPECT_NEAR(q[1] / q[2], p.y, 1e-9);
  }
  // The optical axis meets the ground h / tan(pitch) ahead: the principal point.
  const cv::Vec3d q = h * cv::Vec3d(1.2 / std::tan(0.6), 0.0, 1.0);
  EXPECT_NEAR(q[0] / q[2], cam.cx, 1e-9);
  EXPECT_NEAR(q[1] / q[2], cam.cy, 1e-9);
  // The look point lies on the axis' azimuth between the near edge and the range limit.
  const Eigen::Vector2d look = LookPointInBody(cam, mount, 10.0);
  EXPECT_EQ(look.y(), 0.0);
  EXPECT_GT(look.x(), 1.0);
  EXPECT_LT(look.x(), 10.0);
}

TEST(Geometry, BirdsEyeWarpMakesGroundMetric) {
  // Render a ground texture through the rover camera (via the ground homography), warp back with
  // IPM and compare with the texture itself sampled on the bird's-eye grid.
  const CameraIntrinsics cam = TestCamera();
  const CameraMount mount{1.0, 0.7, 0.0};
  BirdsEyeOptions opt;
  opt.far_m = 4.0;
  opt.half_width_m = 1.5;
  opt.gsd_m_per_px = 0.01;
  auto view = ComputeBirdsEyeView(cam, mount, opt);
  ASSERT_TRUE(view.ok()) << view.status().ToString();
  EXPECT_EQ(view->size.width, 300);
  // Ground texture: 1 cm pixels covering X in [0, 6), Y in [-3, 3); texture pixel (c, r) is at
  // X = 6 - (r + 0.5) * 0.01, Y = 3 - (c + 0.5) * 0.01.
  cv::Mat texture(600, 600, CV_8UC1);
  cv::randu(texture, 0, 255);
  cv::GaussianBlur(texture, texture, cv::Size(0, 0), 3.0);
  const cv::Matx33d ground_from_tex(0, -0.01, 6 - 0.005, -0.01, 0, 3 - 0.005, 0, 0, 1);
  const cv::Matx33d image_from_tex = ImageFromGround(cam, mount) * ground_from_tex;
  cv::Mat rover;
  cv::warpPerspective(texture, rover, cv::Mat(image_from_tex), cv::Size(cam.width, cam.height));
  auto bev = WarpToBirdsEye(rover, cam, *view);
  ASSERT_TRUE(bev.ok());
  EXPECT_EQ(bev->size(), view->size);
  // Expected: the texture resampled on the bird's-eye grid.
  cv::Mat expected;
  const cv::Matx33d tex_from_bev = ground_from_tex.inv() * view->ground_from_bev;
  cv::warpPerspective(texture, expected, cv::Mat(tex_from_bev), view->size,
                      cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
  // Compare the far half (the near half is fine too, but its rover pixels are magnified).
  const cv::Rect roi(20, 20, view->size.width - 40, view->size.height / 2);
  cv::Mat diff;
  cv::absdiff((*bev)(roi), expected(roi), diff);
  EXPECT_LT(cv::mean(diff)[0], 4.0);
  // The grid's pixel <-> ground mapping is consistent.
  const Eigen::Vector2d g = view->GroundOfPixel(10.0, 20.0);
  const cv::Point2d px = view->PixelOfGround(g.x(), g.y());
  EXPECT_NEAR(px.x, 10.0, 1e-9);
  EXPECT_NEAR(px.y, 20.0, 1e-9);
  EXPECT_NEAR(view->GroundOfPixel(0, 0).x() - view->GroundOfPixel(0, 100).x(), 1.0, 1e-12);
  // A far edge nearer than the nearest visible ground is refused.
  opt.far_m = 0.2;
  EXPECT_EQ(ComputeBirdsEyeView(cam, mount, opt).status().code(), StatusCode::kFailedPrecondition);
  EXPECT_FALSE(WarpToBirdsEye(cv::Mat(10, 10, CV_8UC1), cam, *view).ok());
}

TEST(Pnp, RecoversAPoseWithOutliersAndACalibratedCovariance) {
  const CameraIntrinsics cam = TestCamera();
  const CameraMount mount{1.4, 0.45, 0.2};
  const Pose2 truth{105.0, 230.0, 0.8};
  const RigidTransform cam_from_world = CamFromWorld(truth, 12.0, mount);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.5);
  std::vector<Eigen::Vector3d> pts;
  std::vector<cv::Point2f> px;
  // Ground points 2..15 m ahead, +-5 m lateral, bumpy terrain; 30% outliers.
  while (pts.size() < 200) {
    const double x = 2 + 13 * u(rng), y = -5 + 10 * u(rng);
    const double c = std::cos(truth.heading_rad), s = std::sin(truth.heading_rad);
    const Eigen::Vector3d w(truth.x_m + c * x - s * y, truth.y_m + s * x + c * y,
                            12.0 + 0.3 * std::sin(x) * std::cos(2 * y));
    const cv::Point2d p = Project(cam, cam_from_world, w);
    if (p.x < 0 || p.y < 0 || p.x > cam.width - 1 || p.y > cam.height - 1) continue;
    pts.push_back(w);
    if (pts.size() % 10 < 3) {
      px.emplace_back(static_cast<float>(cam.width * u(rng)),
                      static_cast<float>(cam.height * u(rng)));
    } else {
      px.emplace_back(static_cast<float>(p.x + noise(rng)), static_cast<float>(p.y + noise(rng)));
    }
  }
  auto r = EstimatePosePnp(pts, px, cam, PnpOptions());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_TRUE(r->success) << r->message;
  EXPECT_GE(r->num_inliers, 130);
  EXPECT_LE(r->num_inliers, 145);
  EXPECT_LT(r->rms_reprojection_px, 1.0);
  const Eigen::Vector3d c_true = cam_from_world.Inverse().translation;
  const Eigen::Vector3d err = r->camera_center_m - c_true;
  EXPECT_LT(err.norm(), 0.1);
  // The error is within 4 sigma of the reported covariance (per axis).
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT(r->camera_center_covariance(i, i), 0.0);
    EXPECT_LT(std::abs(err(i)), 4.0 * std::sqrt(r->camera_center_covariance(i, i)) + 1e-3);
  }
  Pose2 pose;
  Eigen::Matrix3d cov;
  RoverPoseWithCovariance(r->cam_from_world, r->covariance, mount, &pose, &cov);
  EXPECT_LT(std::hypot(pose.x_m - truth.x_m, pose.y_m - truth.y_m), 0.1);
  EXPECT_LT(std::abs(WrapAngle(pose.heading_rad - truth.heading_rad)), 0.5 * kPi / 180);
  EXPECT_GT(cov(2, 2), 0.0);
  EXPECT_LT(std::sqrt(cov(0, 0)), 0.2);

  // Too few matches, or matches that are all noise, give no pose (not an error).
  auto few = EstimatePosePnp({pts.begin(), pts.begin() + 5}, {px.begin(), px.begin() + 5}, cam,
                             PnpOptions());
  ASSERT_TRUE(few.ok());
  EXPECT_FALSE(few->success);
  std::vector<cv::Point2f> junk;
  for (size_t i = 0; i < pts.size(); ++i) {
    junk.emplace_back(static_cast<float>(cam.width * u(rng)),
                      static_cast<float>(cam.height * u(rng)));
  }
  auto bad = EstimatePosePnp(pts, junk, cam, PnpOptions());
  ASSERT_TRUE(bad.ok());
  EXPECT_FALSE(bad->success);
  EXPECT_FALSE(EstimatePosePnp(pts, {px.begin(), px.begin() + 3}, cam, PnpOptions()).ok());
}

}  // namespace
}  // namespace localizer
}  // namespace helimap
