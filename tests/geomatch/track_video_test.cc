// The --video path of `geomatch track`: a simulated flight written as a video file (MJPEG AVI,
// which OpenCV writes without external codecs), tracked on the orbital image through the CLI;
// the CSV must place most frames within 2 orbital pixels of the truth. Plus the video errors.
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <sstream>

#include "base/file_util.h"
#include "base/logging.h"
#include "geomatch/track_command.h"
#include "tests/geomatch/sim_flight.h"

namespace helimap::geomatch {
namespace {

TEST(TrackVideo, TracksASimulatedFlightVideoThroughTheCli) {
  SetMinLogLevel(LogLevel::kWarning);
  testing::SimFlightOptions fo;
  fo.seed = 1;
  fo.orbital_gsd_m = 0.03;
  fo.video_fps = 2.0;
  fo.max_frames = 24;
  auto flight = testing::MakeSimFlight(fo);
  ASSERT_TRUE(flight.ok()) << flight.status().ToString();
  ASSERT_GE(flight->frames.size(), 20u);
  const std::string dir = ::testing::TempDir() + "/geomatch_track_video";
  ASSERT_TRUE(CreateDirectories(dir).ok());
  const std::string video = dir + "/flight.avi", map = dir + "/orbital.png";
  {
    cv::VideoWriter w(video, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 2.0,
                      flight->frames[0].size());
    ASSERT_TRUE(w.isOpened());
    for (const cv::Mat& f : flight->frames) w.write(f);
  }
  ASSERT_TRUE(cv::imwrite(map, flight->orbital));
  const auto& a = flight->georef.world_from_pixel;
  std::ostringstream json;
  json.precision(17);
  json << "{\"world_from_pixel\":[" << a[0] << "," << a[1] << "," << a[2] << "," << a[3] << ","
       << a[4] << "," << a[5] << "]}";
  ASSERT_TRUE(WriteFileAtomically(dir + "/orbital.json", json.str()).ok());
  const std::string out = dir + "/path.geojson";
  const char* argv[] = {"track",       "--map-image", map.c_str(), "--video",
                        video.c_str(), "--out",       out.c_str()};
  ASSERT_EQ(RunTrackCommand(7, argv), 0);

  auto csv = ReadFileToString(dir + "/path.csv");
  ASSERT_TRUE(csv.ok());
  std::istringstream lines(*csv);
  std::string line;
  std::getline(lines, line);
  ASSERT_EQ(line.rfind("frame,name,time_s,success,failure,features,matches,inliers,u_px,v_px", 0),
            0u);
  int rows = 0, within = 0;
  while (std::getline(lines, line)) {
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) f.push_back(c);
    ASSERT_GE(f.size(), 10u) << line;
    const int frame = std::stoi(f[0]);
    ASSERT_LT(frame, static_cast<int>(flight->truth_px.size()));
    ++rows;
    if (f[3] != "1" && f[3] != "true") continue;
    const double du = std::stod(f[8]) - flight->truth_px[frame].x;
    const double dv = std::stod(f[9]) - flight->truth_px[frame].y;
    if (std::hypot(du, dv) <= 2.0) ++within;
  }
  EXPECT_EQ(rows, static_cast<int>(flight->frames.size()));
  // MJPEG costs a little against the lossless frames (90 % in sim_flight_test).
  EXPECT_GE(within, 0.8 * rows) << within << " of " << rows << " frames within 2 orbital px";
  EXPECT_TRUE(PathExists(dir + "/path.png"));

  const std::string missing = dir + "/nope.mp4";
  const char* nofile[] = {"track",         "--map-image", map.c_str(), "--video",
                          missing.c_str(), "--out",       out.c_str()};
  EXPECT_NE(RunTrackCommand(7, nofile), 0);
  const std::string junk = dir + "/junk.mp4";
  ASSERT_TRUE(WriteFileAtomically(junk, "this is not a video").ok());
  const char* notvideo[] = {"track",      "--map-image", map.c_str(), "--video",
                            junk.c_str(), "--out",       out.c_str()};
  EXPECT_NE(RunTrackCommand(7, notvideo), 0);
}

}  // namespace
}  // namespace helimap::geomatch
