#include "geomatch/tracking.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "base/file_util.h"
#include "geomatch/track_command.h"
#include "geomatch/track_output.h"

namespace helimap::geomatch {
namespace {

// A textured map image: random blobs of many sizes and contrasts.
cv::Mat MakeMap(int size, unsigned seed) {
  cv::Mat m(size, size, CV_8UC3, cv::Scalar(120, 110, 100));
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, size), r(2, 9), c(0, 255);
  for (int i = 0; i < size * size / 150; ++i) {
    cv::circle(m, cv::Point2d(u(rng), u(rng)), static_cast<int>(r(rng)),
               cv::Scalar(c(rng), c(rng), c(rng)), cv::FILLED, cv::LINE_AA);
  }
  cv::GaussianBlur(m, m, cv::Size(0, 0), 1.0);
  return m;
}

TEST(Tracking, DefaultOptionsPassCheck) {
  EXPECT_TRUE(TrackerOptions().Check().ok());
  TrackerOptions o;
  o.min_distance_factor = 0.5;
  const Status s = o.Check();
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("min_distance_factor"), std::string::npos);
  o = TrackerOptions();
  o.ransac_threshold_px = 0;
  EXPECT_NE(o.Check().message().find("ransac_threshold_px"), std::string::npos);
}

TEST(Tracking, ApplyHomographyRejectsPointsAtInfinity) {
  cv::Point2d out;
  EXPECT_TRUE(ApplyHomography(cv::Matx33d(2, 0, 1, 0, 2, 3, 0, 0, 1), {1, 1}, &out));
  EXPECT_DOUBLE_EQ(out.x, 3.0);
  EXPECT_DOUBLE_EQ(out.y, 5.0);
  EXPECT_FALSE(ApplyHomography(cv::Matx33d(1, 0, 0, 0, 1, 0, 1, 0, -1), {1, 0}, &out));
}

TEST(Tracking, VoteKeepsTheConsistentCluster) {
  std::vector<cv::KeyPoint> q, t;
  std::vector<cv::DMatch> m;
  for (int i = 0; i < 10; ++i) {  // Rotation 40 deg, scale 0.5: consistent.
    q.emplace_back(cv::Point2f(i, i), 20.f, 10.f * i);
    t.emplace_back(cv::Point2f(i, i), 10.f, 10.f * i + 40.f);
    m.emplace_back(i, i, 0.1f);
  }
  for (int i = 0; i < 5; ++i) {  // Outliers with unrelated rotations and scales.
    q.emplace_back(cv::Point2f(i, 0), 10.f, 0.f);
    t.emplace_back(cv::Point2f(0, i), 10.f * (i + 2), 100.f + 50.f * i);
    m.emplace_back(10 + i, 10 + i, 0.1f);
  }
  const std::vector<cv::DMatch> kept = VoteOrientationScale(q, t, m, 30.0, 0.5);
  ASSERT_EQ(kept.size(), 10u);
  for (const cv::DMatch& k : kept) EXPECT_LT(k.queryIdx, 10);
}

TEST(Tracking, LocalizesAWarpedCropOfTheMap) {
  const cv::Mat map = MakeMap(600, 3);
  TrackerOptions o;
  o.hessian_threshold = 1000;
  auto tracker = MapImageTracker::Create(map, o);
  ASSERT_TRUE(tracker.ok()) << tracker.status().ToString();
  // frame -> map: rotate 25 deg, scale 0.8 map px per frame px, centre at (330, 270) (COLMAP).
  const double a = 25 * CV_PI / 180, s = 0.8;
  const cv::Point2d centre(330, 270);
  const int w = 320, h = 240;
  cv::Matx33d map_from_frame(s * std::cos(a), -s * std::sin(a), 0, s * std::sin(a), s * std::cos(a),
                             0, 0, 0, 1);
  cv::Point2d c0;
  ApplyHomography(map_from_frame, {w / 2.0, h / 2.0}, &c0);
  map_from_frame(0, 2) = centre.x - c0.x;
  map_from_frame(1, 2) = centre.y - c0.y;
  // warpPerspective works in OpenCV pixels: shift the COLMAP homography by 0.5.
  const cv::Matx33d to_cv(1, 0, -0.5, 0, 1, -0.5, 0, 0, 1), from_cv(1, 0, 0.5, 0, 1, 0.5, 0, 0, 1);
  cv::Mat frame;
  cv::warpPerspective(map, frame, cv::Mat(to_cv * map_from_frame * from_cv), cv::Size(w, h),
                      cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
  const FrameResult r = tracker->Track(frame, 4, "f4");
  ASSERT_TRUE(r.success) << TrackFailureName(r.failure) << " " << r.message;
  EXPECT_EQ(r.frame_index, 4);
  EXPECT_GE(r.num_inliers, o.min_inliers);
  EXPECT_NEAR(r.position_px.x, centre.x, 0.5);
  EXPECT_NEAR(r.position_px.y, centre.y, 0.5);
}

TEST(Tracking, BlankAndUnrelatedFramesFailWithAReason) {
  const cv::Mat map = MakeMap(400, 5);
  TrackerOptions o;
  o.hessian_threshold = 1000;
  auto tracker = MapImageTracker::Create(map, o);
  ASSERT_TRUE(tracker.ok());
  const FrameResult blank = tracker->Track(cv::Mat(240, 320, CV_8UC3, cv::Scalar::all(90)));
  EXPECT_FALSE(blank.success);
  EXPECT_EQ(blank.failure, TrackFailure::kTooFewFeatures);
  const FrameResult other = tracker->Track(MakeMap(400, 99)(cv::Rect(0, 0, 320, 240)));
  EXPECT_FALSE(other.success);
  EXPECT_NE(other.failure, TrackFailure::kNone);
  const FrameResult empty = tracker->Track(cv::Mat());
  EXPECT_EQ(empty.failure, TrackFailure::kBadImage);
  EXPECT_FALSE(MapImageTracker::Create(cv::Mat(50, 50, CV_8UC1, cv::Scalar(0)), o).ok());
}

TEST(Tracking, PathOutputsListFailuresAndSmooth) {
  std::vector<FrameResult> frames(5);
  for (int i = 0; i < 5; ++i) {
    frames[i].frame_index = i;
    frames[i].success = i != 2;
    frames[i].failure = i == 2 ? TrackFailure::kTooFewInliers : TrackFailure::kNone;
    frames[i].position_px = {10.0 * i, i == 3 ? 100.0 : 5.0};  // Frame 3 is an outlier in v.
    frames[i].num_inliers = 20;
  }
  MapGeoref g;
  g.world_from_pixel = {0.1, 0, 0, 0, -0.1, 50};
  const std::vector<PathPoint> raw = BuildPath(frames, 0, &g);
  EXPECT_DOUBLE_EQ(raw[3].position_px.y, 100.0);
  EXPECT_FALSE(raw[2].has_world);
  EXPECT_NEAR(raw[1].world_m.x, 1.0, 1e-12);
  EXPECT_NEAR(raw[1].world_m.y, 49.5, 1e-12);
  const std::vector<PathPoint> smooth = BuildPath(frames, 2, &g);
  EXPECT_DOUBLE_EQ(smooth[3].position_px.y, 5.0);  // The running median removes the outlier.
  const std::string csv = PathToCsv(smooth);
  EXPECT_NE(csv.find("2,,,0,too_few_inliers"), std::string::npos) << csv;
  const std::string geojson = PathToGeoJson(smooth);
  EXPECT_NE(geojson.find("\"helimap_coordinates\": \"map\""), std::string::npos);
  EXPECT_NE(geojson.find("\"geometry\": null"), std::string::npos);
  auto png = DrawPath(MakeMap(100, 1), smooth);
  ASSERT_TRUE(png.ok());
  EXPECT_EQ(png->type(), CV_8UC3);
}

TEST(Tracking, CommandWritesPathFilesAndRejectsBadArguments) {
  const std::string dir = ::testing::TempDir() + "/geomatch_track_cmd";
  ASSERT_TRUE(CreateDirectories(dir + "/frames").ok());
  const cv::Mat map = MakeMap(500, 11);
  ASSERT_TRUE(cv::imwrite(dir + "/map.png", map));
  ASSERT_TRUE(
      WriteFileAtomically(dir + "/map.json", "{\"world_from_pixel\":[0.1,0,0,0,-0.1,50]}").ok());
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(cv::imwrite(dir + "/frames/00000" + std::to_string(i) + ".png",
                            map(cv::Rect(60 + 60 * i, 100, 240, 180))));
  }
  cv::imwrite(dir + "/frames/000003.png", cv::Mat(180, 240, CV_8UC3, cv::Scalar::all(80)));
  const std::string map_path = dir + "/map.png", frames = dir + "/frames",
                    out = dir + "/path.geojson";
  const char* argv[] = {"track",        "--map-image",  map_path.c_str(),  "--images",
                        frames.c_str(), "--out",        out.c_str(),       "--hessian",
                        "1000",         "--geo-origin", "34.2,-118.17,300"};
  ASSERT_EQ(RunTrackCommand(11, argv), 0);
  auto csv = ReadFileToString(dir + "/path.csv");
  ASSERT_TRUE(csv.ok());
  EXPECT_NE(csv->find("000003.png"), std::string::npos);
  EXPECT_NE(csv->find("too_few_features"), std::string::npos);
  EXPECT_TRUE(PathExists(dir + "/path.png"));
  auto gj = ReadFileToString(out);
  ASSERT_TRUE(gj.ok());
  EXPECT_NE(gj->find("\"helimap_coordinates\": \"geodetic\""), std::string::npos);

  const char* bad[] = {"track", "--map-image", map_path.c_str(), "--out", out.c_str()};
  EXPECT_EQ(RunTrackCommand(5, bad), 2);  // Neither --video nor --images.
  const std::string missing = dir + "/nope.png";
  const char* nomap[] = {"track",        "--map-image", missing.c_str(), "--images",
                         frames.c_str(), "--out",       out.c_str()};
  EXPECT_NE(RunTrackCommand(7, nomap), 0);
}

}  // namespace
}  // namespace helimap::geomatch
