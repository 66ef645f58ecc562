// Scene folders: layout, determinism (same seed -> byte-identical files), georeferencing.
#include "sim/scene.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "base/file_util.h"
#include "sim/evaluate.h"
#include "tests/skip_or_fail.h"

namespace helimap::sim {
namespace {

namespace fs = std::filesystem;

std::string TempDir(const std::string& name) {
  const std::string d =
      (fs::temp_directory_path() / ("helimap_sim_" + name + "_" + std::to_string(getpid())))
          .string();
  fs::remove_all(d);
  return d;
}

// A cheap variant of the small preset: tiny frames, few rover steps.
SceneOptions TinyScene(uint64_t seed) {
  auto o = SceneOptions::FromPreset("small", TerrainType::kRich, seed);
  EXPECT_TRUE(o.ok());
  o->aerial_camera = o->aerial_camera.Scaled(0.375);
  o->rover_camera = o->rover_camera.Scaled(0.375);
  o->rover.steps = 6;
  o->terrain.markers.push_back({4.0, 4.0, 0.12});
  return *o;
}

std::map<std::string, std::string> ReadTree(const std::string& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    auto bytes = ReadFileToString(e.path().string());
    EXPECT_TRUE(bytes.ok());
    files[fs::relative(e.path(), dir).string()] = *bytes;
  }
  return files;
}

TEST(SimScene, PresetsPassCheckAndUnknownPresetFails) {
  for (const char* p : {"small", "yard", "large"}) {
    for (TerrainType t : {TerrainType::kRich, TerrainType::kPoor, TerrainType::kRepetitive}) {
      auto o = SceneOptions::FromPreset(p, t, 1);
      EXPECT_TRUE(o.ok()) << p;
    }
  }
  EXPECT_FALSE(SceneOptions::FromPreset("huge", TerrainType::kRich, 1).ok());
  SceneOptions bad = TinyScene(1);
  bad.rover.x1_m = 100.0;
  EXPECT_FALSE(bad.Check().ok());
}

TEST(SimScene, SameSeedGivesIdenticalFilesAndLayoutIsComplete) {
  const std::string a = TempDir("a"), b = TempDir("b"), c = TempDir("c");
  auto sa = WriteScene(TinyScene(7), a);
  ASSERT_TRUE(sa.ok()) << sa.status().ToString();
  auto sb = WriteScene(TinyScene(7), b);
  ASSERT_TRUE(sb.ok());
  SceneOptions other = TinyScene(8);
  other.survey.video_fps = 0;
  ASSERT_TRUE(WriteScene(other, c).ok());
  const auto fa = ReadTree(a), fb = ReadTree(b), fc = ReadTree(c);
  for (const char* f : {"scene.json",
                        "aerial/cameras.json",
                        "aerial/poses.csv",
                        "aerial/gps.csv",
                        "aerial/video_telemetry.csv",
                        "aerial/video_poses.csv",
                        "aerial/images/000000.png",
                        "rover/images/000005.png",
                        "rover/cameras.json",
                        "rover/poses.csv",
                        "rover/path.csv",
                        "rover/odometry.csv",
                        "rover/mount.json",
                        "orbital/orbital.png",
                        "orbital/orbital.json",
                        "truth/orthophoto.png",
                        "truth/orthophoto.json",
                        "truth/dem.tiff",
                        "truth/dem.json",
                        "truth/points.csv"}) {
    EXPECT_EQ(fa.count(f), 1u) << "missing " << f;
  }
  EXPECT_TRUE(fa.count("aerial/video.mp4") == 1 || fa.count("aerial/video.avi") == 1);
  ASSERT_EQ(fa.size(), fb.size());
  for (const auto& [name, bytes] : fa) {
    ASSERT_EQ(fb.count(name), 1u) << name;
    EXPECT_TRUE(bytes == fb.at(name)) << name << " differs between two runs with the same seed";
  }
  EXPECT_NE(fa.at("aerial/images/000000.png"), fc.at("aerial/images/000000.png"));
  EXPECT_EQ(fc.count("aerial/video.mp4"), 0u);
  // Headers of the documented CSVs.
  EXPECT_EQ(fa.at("aerial/poses.csv").rfind("name,time_s,qw,qx,qy,qz,tx,ty,tz\n", 0), 0u);
  EXPECT_EQ(fa.at("rover/path.csv").rfind("step,time_s,x_m,y_m,z_m,heading_rad,slip\n", 0), 0u);
  EXPECT_EQ(fa.at("rover/odometry.csv").rfind("step,time_s,dx_m,dy_m,dheading_rad\n0,", 0), 0u);
  auto j = nlohmann::json::parse(fa.at("scene.json"));
  EXPECT_EQ(j["counts"]["rover_frames"], 6);
  EXPECT_EQ(j["terrain"], "rich");
  EXPECT_EQ(j["extent_m"][0], 8.0);
  EXPECT_EQ(j["geo_origin"]["ellipsoid"]["name"], "WGS84");

  // Georeferencing: the marker at world (4, 4) is white in the orthophoto and the DEM height at
  // its vertex matches the terrain.
  const cv::Mat ortho = cv::imread(a + "/truth/orthophoto.png");
  auto oj = nlohmann::json::parse(fa.at("truth/orthophoto.json"));
  const double ga = oj["world_from_pixel"][0], gc = oj["world_from_pixel"][2];
  const double ge = oj["world_from_pixel"][4], gf = oj["world_from_pixel"][5];
  const int u = static_cast<int>((4.0 - gc) / ga), v = static_cast<int>((4.0 - gf) / ge);
  const cv::Vec3b px = ortho.at<cv::Vec3b>(v, u);
  EXPECT_GT(px[0], 200);
  EXPECT_GT(px[1], 200);
  const cv::Vec3b off = ortho.at<cv::Vec3b>(v, u + 30);  // 0.3 m east: sand.
  EXPECT_LT(off[0], 180);
  const cv::Mat dem = cv::imread(a + "/truth/dem.tiff", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(dem.type(), CV_32F);
  auto dj = nlohmann::json::parse(fa.at("truth/dem.json"));
  EXPECT_EQ(dem.cols, dj["width"].get<int>());
  auto scene = BuildScene(TinyScene(7));
  ASSERT_TRUE(scene.ok());
  // DEM pixel (col i, row r) centre u = i + 0.5 -> x = a u + c, y = e v + f.
  const double da = dj["world_from_pixel"][0], dc = dj["world_from_pixel"][2];
  const double de = dj["world_from_pixel"][4], df = dj["world_from_pixel"][5];
  for (int r = 10; r < dem.rows; r += 173) {
    for (int i = 7; i < dem.cols; i += 151) {
      const double x = da * (i + 0.5) + dc, y = de * (r + 0.5) + df;
      EXPECT_NEAR(dem.at<float>(r, i), scene->terrain->HeightAt(x, y), 1e-5);
    }
  }
  // The truth files feed the evaluator: the true path scores zero error.
  auto truth = ReadGroundTruth(a);
  ASSERT_TRUE(truth.ok()) << truth.status().ToString();
  EXPECT_EQ(truth->rover.size(), 6u);
  EXPECT_EQ(truth->rover[3].name, "000003.png");
  fs::remove_all(a);
  fs::remove_all(b);
  fs::remove_all(c);
}

// Decodes `path`; returns the luma PSNR (dB) of its frames against `reference` (BGR) and counts
// the frames. Luma: the chroma is subsampled 2x2 even at the best quality, and features use grey.
double VideoPsnr(const std::string& path, const std::vector<cv::Mat>& reference, int* frames) {
  cv::VideoCapture cap(path);
  EXPECT_TRUE(cap.isOpened()) << path;
  double sq = 0.0, n = 0.0;
  *frames = 0;
  cv::Mat f;
  while (cap.read(f)) {
    if (*frames < static_cast<int>(reference.size()) && f.size() == reference[*frames].size()) {
      cv::Mat a, b, d;
      cv::cvtColor(f, a, cv::COLOR_BGR2GRAY);
      cv::cvtColor(reference[*frames], b, cv::COLOR_BGR2GRAY);
      cv::absdiff(a, b, d);
      d.convertTo(d, CV_64F);
      sq += d.dot(d);
      n += static_cast<double>(d.total() * d.channels());
    }
    ++*frames;
  }
  return n > 0 ? 10.0 * std::log10(255.0 * 255.0 / std::max(sq / n, 1e-12)) : 0.0;
}

TEST(SimScene, VideoIsH264AtTheRequestedQuality) {
  SceneOptions o = TinyScene(3);
  o.write_aerial = o.write_rover_images = o.write_truth_images = false;
  o.video_crf = 52;
  EXPECT_NE(o.Check().message().find("video_crf"), std::string::npos);
  o.video_crf = 30;
  // The frames as rendered, before the codec.
  auto scene = BuildScene(o);
  ASSERT_TRUE(scene.ok());
  const CameraModel vcam = o.aerial_camera.Scaled(o.video_scale);
  std::vector<cv::Mat> rendered;
  for (const TimedPose& tp : scene->survey.video) {
    rendered.push_back(RenderSurveyFrame(*scene, tp, AerialSequence::kVideo).image);
  }
  ASSERT_GT(rendered.size(), 5u);
  if (std::system("ffmpeg -version > /dev/null 2>&1") != 0) {
    HELIMAP_SKIP_OR_FAIL("no ffmpeg: the video is encoded by OpenCV at a fixed quality");
  }
  // A lower CRF keeps more of the frames, in a larger file; scene.json records the settings.
  std::map<int, double> psnr, bpp;
  for (int crf : {40, 10}) {
    o.video_crf = crf;
    const std::string dir = TempDir("crf" + std::to_string(crf));
    auto s = WriteScene(o, dir);
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    EXPECT_EQ(s->video_codec, "h264");
    EXPECT_EQ(s->video_path, dir + "/aerial/video.mp4");
    int frames = 0;
    psnr[crf] = VideoPsnr(s->video_path, rendered, &frames);
    EXPECT_EQ(frames, static_cast<int>(rendered.size()));
    bpp[crf] = s->video_bits_per_pixel;
    auto j = nlohmann::json::parse(*ReadFileToString(dir + "/scene.json"));
    EXPECT_EQ(j["video_encoding"]["codec"], "h264");
    EXPECT_NE(j["video_encoding"]["encoder"].get<std::string>().find("-crf " + std::to_string(crf)),
              std::string::npos);
    EXPECT_EQ(j["video_encoding"]["width"], vcam.width);
    EXPECT_NEAR(j["video_encoding"]["bits_per_pixel"].get<double>(), bpp[crf], 1e-9);
    fs::remove_all(dir);
  }
  std::printf("luma PSNR: crf 10 %.2f dB (%.2f bit/pixel), crf 40 %.2f dB (%.2f)\n", psnr[10],
              bpp[10], psnr[40], bpp[40]);
  EXPECT_GT(psnr[10], psnr[40] + 5.0) << "the CRF did not reach the encoder";
  EXPECT_GT(psnr[10], 40.0);
  EXPECT_GT(bpp[10], 4.0 * bpp[40]);
  // Without ffmpeg, OpenCV's writer still records the flight.
  o.video_ffmpeg = "/nonexistent/ffmpeg";
  const std::string dir = TempDir("opencv");
  auto s = WriteScene(o, dir);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->video_encoder_options.rfind("opencv", 0), 0u) << s->video_encoder_options;
  int frames = 0;
  EXPECT_GT(VideoPsnr(s->video_path, rendered, &frames), 25.0);
  EXPECT_EQ(frames, static_cast<int>(rendered.size()));
  fs::remove_all(dir);
}

TEST(SimScene, UnwritableDirectoryIsAnError) {
  SceneOptions o = TinyScene(1);
  o.write_aerial = o.write_rover_images = o.write_truth_images = false;
  o.survey.video_fps = 0;
  auto s = WriteScene(o, "/proc/helimap_cannot_write_here");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find("/proc/helimap_cannot_write_here"), std::string::npos);
}

}  // namespace
}  // namespace helimap::sim
