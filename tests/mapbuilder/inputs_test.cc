// Image input (EXIF, intrinsics scaling, bad files), telemetry parsing, video keyframes and the
// feature cache file.
#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <random>

#include "base/file_util.h"
#include "mapbuilder/image_input.h"
#include "mapbuilder/telemetry.h"
#include "mapbuilder/video_input.h"
#include "tests/skip_or_fail.h"

namespace helimap::mapbuilder {
namespace {
namespace fs = std::filesystem;

std::string TempDir(const std::string& name) {
  const std::string d =
      (fs::temp_directory_path() / ("helimap_mb_" + name + "_" + std::to_string(::getpid())))
          .string();
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

cv::Mat Texture(int w, int h, unsigned seed) {
  cv::Mat img(h, w, CV_8UC3);
  cv::randu(img, 0, 255);
  cv::GaussianBlur(img, img, cv::Size(0, 0), 2.0);
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> ux(0, w), uy(0, h), ur(3, 25), uc(0, 255);
  for (int i = 0; i < w * h / 400; ++i) {
    cv::circle(img, {ux(rng), uy(rng)}, ur(rng), cv::Scalar(uc(rng), uc(rng), uc(rng)), -1);
  }
  return img;
}

// Writes a JPEG with EXIF describing a 4000x3000 original, as a resized camera image would.
void WriteJpegWithExif(const std::string& path, int w, int h, bool with_gps) {
  cv::Mat bgr = Texture(w, h, 1), rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  OIIO::ImageSpec spec(w, h, 3, OIIO::TypeDesc::UINT8);
  spec.attribute("Exif:FocalLength", 4.5f);
  spec.attribute("Exif:FocalPlaneXResolution", 16393.4f);
  spec.attribute("Exif:FocalPlaneYResolution", 16393.4f);
  spec.attribute("Exif:FocalPlaneResolutionUnit", 2);
  spec.attribute("Exif:PixelXDimension", 4000);
  spec.attribute("Exif:PixelYDimension", 3000);
  spec.attribute("Exif:DateTimeOriginal", "2014:10:19 13:20:51");
  if (with_gps) {
    const float lat[3] = {30, 10, 16.404f}, lon[3] = {98, 5, 23.97f};
    spec.attribute("GPS:Latitude", OIIO::TypeDesc(OIIO::TypeDesc::FLOAT, 3), lat);
    spec.attribute("GPS:LatitudeRef", "N");
    spec.attribute("GPS:Longitude", OIIO::TypeDesc(OIIO::TypeDesc::FLOAT, 3), lon);
    spec.attribute("GPS:LongitudeRef", "W");
    spec.attribute("GPS:Altitude", 317.3f);
    spec.attribute("GPS:AltitudeRef", 0);
  }
  auto out = OIIO::ImageOutput::create(path);
  ASSERT_TRUE(out && out->open(path, spec));
  ASSERT_TRUE(out->write_image(OIIO::TypeDesc::UINT8, rgb.data));
  out->close();
}

TEST(ImageInput, OptionsDefaultsPassCheck) {
  EXPECT_TRUE(ImageScanOptions().Check().ok());
  EXPECT_TRUE(KeyframeOptions().Check().ok());
  KeyframeOptions k;
  k.min_overlap = 0.95;  // Above the target.
  EXPECT_FALSE(k.Check().ok());
}

TEST(ImageInput, ExifIntrinsicsAreScaledToDecodedSize) {
  const std::string dir = TempDir("exif");
  WriteJpegWithExif(dir + "/a.jpg", 800, 600, true);
  auto rec = ProbeImage(dir + "/a.jpg", "a.jpg");
  ASSERT_TRUE(rec.ok()) << rec.status().ToString();
  EXPECT_EQ(rec->width, 800);
  ASSERT_TRUE(rec->exif.focal_length_mm.has_value());
  ASSERT_TRUE(rec->gps.has_value());
  EXPECT_NEAR(rec->gps->lat_deg, 30.171223, 1e-5);
  EXPECT_NEAR(rec->gps->lon_deg, -98.089992, 1e-5);
  EXPECT_NEAR(rec->gps->alt_m, 317.3, 1e-3);
  ASSERT_TRUE(rec->time_s.has_value());
  EXPECT_NEAR(*rec->time_s, 1413724851.0, 1e-6);  // 2014-10-19 13:20:51 UTC.
  const CameraIntrinsics c = IntrinsicsPriorFromExif(*rec);
  // 4.5 mm * 16393.4 px/in / 25.4 mm/in = 2904.4 px at 4000 px wide -> 580.9 px at 800.
  EXPECT_NEAR(c.focal_px(), 4.5 * 16393.4 / 25.4 * 800.0 / 4000.0, 0.01);
  EXPECT_EQ(c.model, "SIMPLE_RADIAL");
  EXPECT_NEAR(c.params[1], 400.0, 1e-9);
  // Without EXIF: COLMAP's default guess.
  cv::imwrite(dir + "/b.png", Texture(320, 240, 2));
  auto png = ProbeImage(dir + "/b.png", "b.png");
  ASSERT_TRUE(png.ok());
  EXPECT_FALSE(png->gps.has_value());
  EXPECT_NEAR(IntrinsicsPriorFromExif(*png, "OPENCV").focal_px(), 1.2 * 320, 1e-9);
  fs::remove_all(dir);
}

TEST(ImageInput, CaliterraExifMatchesItsReadme) {
  const std::string path = "../shared/datasets/caliterra/images/IMG_9354.jpg";
  if (!fs::exists(path)) HELIMAP_SKIP_OR_FAIL("caliterra data set not present at " + path);
  auto rec = ProbeImage(path, "IMG_9354.jpg");
  ASSERT_TRUE(rec.ok());
  EXPECT_EQ(rec->width, 1600);
  EXPECT_EQ(*rec->exif.exif_width, 4000);
  EXPECT_NEAR(IntrinsicsPriorFromExif(*rec).focal_px(), 1161.8, 0.5);
}

TEST(ImageInput, ScanSkipsBadFilesAndDecodes16Bit) {
  const std::string dir = TempDir("scan");
  WriteJpegWithExif(dir + "/good.jpg", 320, 240, false);
  {  // A 16-bit TIFF.
    cv::Mat t16;
    Texture(200, 100, 3).convertTo(t16, CV_16UC3, 257.0);
    ASSERT_TRUE(cv::imwrite(dir + "/deep.tif", t16));
  }
  {  // Garbage with an image extension.
    std::ofstream(dir + "/garbage.png") << "this is not a PNG";
  }
  {  // A truncated JPEG: the header reads, the pixels do not.
    auto whole = ReadFileToString(dir + "/good.jpg");
    ASSERT_TRUE(whole.ok());
    ASSERT_TRUE(
        WriteFileAtomically(dir + "/truncated.jpg", whole->substr(0, whole->size() / 2)).ok());
  }
  std::ofstream(dir + "/notes.txt") << "ignored";
  auto scan = ScanImageFolder(dir, ImageScanOptions());
  ASSERT_TRUE(scan.ok());
  ASSERT_EQ(scan->skipped.size(), 1u);
  EXPECT_EQ(scan->skipped[0].name, "garbage.png");
  ASSERT_EQ(scan->images.size(), 3u);  // deep.tif, good.jpg, truncated.jpg (sorted).
  EXPECT_EQ(scan->images[0].name, "deep.tif");
  EXPECT_EQ(scan->images[0].bits_per_sample, 16);
  auto deep = LoadImage8(dir + "/deep.tif");
  ASSERT_TRUE(deep.ok()) << deep.status().ToString();
  EXPECT_EQ(deep->type(), CV_8UC3);
  EXPECT_GT(cv::mean(*deep)[0], 50.0);  // Rescaled from 16 bits, not clipped to 255 or 0.
  EXPECT_LT(cv::mean(*deep)[0], 200.0);
  auto trunc = LoadImage8(dir + "/truncated.jpg");
  ASSERT_FALSE(trunc.ok());
  EXPECT_NE(trunc.status().message().find("truncated.jpg"), std::string::npos);
  EXPECT_EQ(LoadImage8(dir + "/missing.png").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(ScanImageFolder(dir + "/nope", ImageScanOptions()).status().code(),
            StatusCode::kNotFound);
  fs::remove_all(dir);
}

TEST(ImageInput, SymlinkedSubsetKeepsTheLinksNames) {
  // A map from a subset of a survey: a folder of symlinks into the full image folder. The image
  // names (what packages and COLMAP store) must be the links' names, not paths to the targets.
  const std::string all = TempDir("links_all");
  const std::string subset = TempDir("links_subset");
  WriteJpegWithExif(all + "/IMG_0001.jpg", 320, 240, true);
  WriteJpegWithExif(all + "/IMG_0002.jpg", 320, 240, true);
  fs::create_symlink(all + "/IMG_0002.jpg", subset + "/IMG_0002.jpg");
  auto scan = ScanImageFolder(subset, ImageScanOptions());
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  ASSERT_EQ(scan->images.size(), 1u);
  EXPECT_EQ(scan->images[0].name, "IMG_0002.jpg");
  fs::remove_all(all);
  fs::remove_all(subset);
}
TEST(ImageInput, CamerasJsonAndScaling) {
  const std::string dir = TempDir("camjson");
  ASSERT_TRUE(WriteFileAtomically(dir + "/cameras.json",
                                  R"({"model":"OPENCV","width":800,"height":600,)"
                                  R"("params":[700,710,400,300,0.01,0,0,0]})")
                  .ok());
  auto c = ReadCamerasJson(dir + "/cameras.json");
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  const CameraIntrinsics half = ScaleIntrinsics(*c, 400, 300);
  EXPECT_DOUBLE_EQ(half.params[0], 350);
  EXPECT_DOUBLE_EQ(half.params[1], 355);
  EXPECT_DOUBLE_EQ(half.params[3], 150);
  EXPECT_DOUBLE_EQ(half.params[4], 0.01);
  ASSERT_TRUE(WriteFileAtomically(dir + "/bad.json",
                                  R"({"model":"OPENCV","width":800,"height":600,"params":[1,2]})")
                  .ok());
  auto bad = ReadCamerasJson(dir + "/bad.json");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("bad.json"), std::string::npos);
  fs::remove_all(dir);
}

TEST(Telemetry, SimulatorCsvAndInterpolation) {
  auto t = ParseTelemetryCsv(
      "frame,time_s,lat_deg,lon_deg,alt_m\n0,0.0,10.0,20.0,100\n1,1.0,10.001,20.002,110\n",
      "t.csv");
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  ASSERT_EQ(t->samples.size(), 2u);
  auto g = t->At(0.25);
  ASSERT_TRUE(g.has_value());
  EXPECT_NEAR(g->lat_deg, 10.00025, 1e-12);
  EXPECT_NEAR(g->lon_deg, 20.0005, 1e-12);
  EXPECT_NEAR(g->alt_m, 102.5, 1e-9);
  EXPECT_FALSE(t->At(5.0).has_value());  // Far outside the covered time.
  auto named =
      ParseTelemetryCsv("name,time_s,lat_deg,lon_deg,alt_m\n000001.png,0.5,1,2,3\n", "g.csv");
  ASSERT_TRUE(named.ok());
  ASSERT_TRUE(named->ForName("000001.png").has_value());
  EXPECT_FALSE(named->ForName("x.png").has_value());
  auto bad = ParseTelemetryCsv("frame,time_s,lat_deg,lon_deg,alt_m\n0,0,abc,20,1\n", "bad.csv");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("bad.csv:2"), std::string::npos);
  EXPECT_FALSE(ParseTelemetryCsv("a,b\n1,2\n", "h.csv").ok());
}

TEST(Telemetry, DjiSrtBothConventions) {
  const std::string modern =
      "1\n00:00:00,000 --> 00:00:00,033\n<font size=\"28\">FrameCnt: 1, DiffTime: 33ms\n"
      "2023-01-01 12:00:00.123\n[iso: 100] [latitude: 22.123456] [longitude: 113.654321] "
      "[rel_alt: 50.000 abs_alt: 120.500] </font>\n\n"
      "2\n00:00:01,000 --> 00:00:01,033\n[latitude: 22.123556] [longtitude: 113.654421] "
      "[rel_alt: 51.000 abs_alt: 121.500]\n";
  auto m = ParseDjiSrt(modern, "a.SRT");
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  ASSERT_EQ(m->samples.size(), 2u);
  EXPECT_NEAR(m->samples[0].gps.lat_deg, 22.123456, 1e-9);
  EXPECT_NEAR(m->samples[1].gps.lon_deg, 113.654421, 1e-9);  // Misspelt "longtitude".
  EXPECT_NEAR(m->samples[0].gps.alt_m, 120.5, 1e-9);
  EXPECT_NEAR(m->samples[1].time_s, 1.0, 1e-9);
  const std::string old =
      "1\r\n00:00:02,500 --> 00:00:03,000\r\nHOME(113.0,22.0) 2017.01.01 12:00:00\r\n"
      "GPS(113.5,22.5,18) BAROMETER:35.2\r\n\r\n";
  auto o = ParseDjiSrt(old, "b.srt");
  ASSERT_TRUE(o.ok()) << o.status().ToString();
  ASSERT_EQ(o->samples.size(), 1u);
  EXPECT_NEAR(o->samples[0].gps.lat_deg, 22.5, 1e-12);
  EXPECT_NEAR(o->samples[0].gps.lon_deg, 113.5, 1e-12);
  EXPECT_NEAR(o->samples[0].gps.alt_m, 35.2, 1e-12);
  EXPECT_NEAR(o->samples[0].time_s, 2.5, 1e-12);
  EXPECT_FALSE(ParseDjiSrt("1\n00:00:00,000 --> 00:00:01,000\nno position\n", "c.srt").ok());
}

TEST(Video, FastPanStillGivesAKeyframePerLargeStep) {
  // A sparse video: 480 px frames panning 130 px per frame (27 % of the width, the 1 frame/s
  // survey video of the simulator at full resolution). Every frame overlaps the previous one by
  // only 73 %, below the 80 % target, so every frame must be a keyframe. With a 3-level LK
  // pyramid (capture range ~80 px) the tracks slid to near-zero motion, the overlap read high and
  // only a third of the frames were kept (the map of such a video then failed).
  const std::string dir = TempDir("video_fast");
  const std::string video = dir + "/fast.avi";
  const cv::Mat world = Texture(3200, 480, 7);
  const int w = 480, h = 360;
  int frames = 0;
  {
    cv::VideoWriter writer(video, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 1.0, {w, h});
    ASSERT_TRUE(writer.isOpened());
    for (int x = 0; x + w <= world.cols; x += 130, ++frames) {
      writer.write(world(cv::Rect(x, 60, w, h)).clone());
    }
  }
  KeyframeOptions o;
  auto r = SelectKeyframes(video, dir + "/kf", o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(static_cast<int>(r->keyframes.size()), frames);
  for (size_t k = 1; k < r->keyframes.size(); ++k) {
    EXPECT_NEAR(r->keyframes[k].overlap_with_previous, 1.0 - 130.0 / w, 0.05) << k;
  }
  fs::remove_all(dir);
}

TEST(Video, SmallFramesWithFewCornersAreNotAllKeyframes) {
  // The simulator's 256x192 survey frames have fewer Shi-Tomasi corners than 30 % of max_corners
  // (120): the track-loss test used that fraction of max_corners, so every frame read as "lost"
  // and became a keyframe, whatever the overlap. It must use the keyframe's own corner count.
  const std::string dir = TempDir("video_sparse");
  const std::string video = dir + "/sparse.avi";
  cv::Mat world(192, 1400, CV_8UC3, cv::Scalar(90, 100, 120));
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> ux(0, world.cols), uy(0, world.rows), uc(150, 255);
  for (int i = 0; i < 150; ++i) {
    cv::circle(world, {ux(rng), uy(rng)}, 7, cv::Scalar(uc(rng), uc(rng), uc(rng)), -1);
  }
  cv::GaussianBlur(world, world, cv::Size(0, 0), 1.0);
  const int w = 256, h = 192, step = 8;
  std::vector<cv::Point2f> corners;
  cv::Mat gray;
  cv::cvtColor(world(cv::Rect(0, 0, w, h)), gray, cv::COLOR_BGR2GRAY);
  cv::goodFeaturesToTrack(gray, corners, 400, 0.01, 8.0);
  KeyframeOptions o;
  ASSERT_LT(corners.size(), o.min_track_fraction * o.max_corners) << "not a sparse frame";
  ASSERT_GE(corners.size(), 20u);
  int frames = 0;
  {
    cv::VideoWriter writer(video, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 4.0, {w, h});
    ASSERT_TRUE(writer.isOpened());
    for (int x = 0; x + w <= world.cols; x += step, ++frames) {
      writer.write(world(cv::Rect(x, 0, w, h)).clone());
    }
  }
  auto r = SelectKeyframes(video, dir + "/kf", o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  // A keyframe when 10 % of the width (25.6 px, 4 frames of 8 px) has gone by: ~36 of 144 frames.
  const int expected = frames * step / static_cast<int>(w * (1.0 - o.target_overlap) + step);
  EXPECT_GE(static_cast<int>(r->keyframes.size()), expected * 3 / 4);
  EXPECT_LE(static_cast<int>(r->keyframes.size()), expected * 3 / 2);
  EXPECT_LT(static_cast<int>(r->keyframes.size()), frames / 2);
  fs::remove_all(dir);
}

TEST(Video, KeyframesSkipBlackBlurredAndDuplicateFrames) {
  const std::string dir = TempDir("video");
  const std::string video = dir + "/flight.avi";
  const cv::Mat world = Texture(2400, 400, 5);
  const int w = 320, h = 240;
  {
    cv::VideoWriter writer(video, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0, {w, h});
    ASSERT_TRUE(writer.isOpened());
    for (int i = 0; i < 5; ++i) writer.write(cv::Mat::zeros(h, w, CV_8UC3));  // Black start.
    for (int i = 0; i < 10; ++i) writer.write(world(cv::Rect(0, 80, w, h)).clone());  // Hover.
    for (int x = 0; x <= 1200; x += 8) {  // Pan right 8 px per frame; frame 60 is blurred.
      cv::Mat f = world(cv::Rect(x, 80, w, h)).clone();
      if (x == 8 * 25) cv::GaussianBlur(f, f, cv::Size(0, 0), 6.0);
      writer.write(f);
    }
  }
  KeyframeOptions o;
  auto r = SelectKeyframes(video, dir + "/kf", o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->frames_black, 5);
  EXPECT_GE(r->frames_duplicate, 9);
  // 1200 px of pan, a keyframe when 10 % of the 320 px width (32 px, 4-5 frames) have gone by:
  // 30-38 keyframes plus the first (at a 0.8 target: 15-26).
  EXPECT_GE(r->keyframes.size(), 28u);
  EXPECT_LE(r->keyframes.size(), 40u);
  EXPECT_EQ(r->keyframes.front().frame_index, 5);  // First non-black frame.
  for (size_t k = 0; k < r->keyframes.size(); ++k) {
    EXPECT_NE(r->keyframes[k].frame_index, 15 + 25) << "blurred frame chosen";
    EXPECT_TRUE(fs::exists(r->keyframes[k].path));
    EXPECT_NEAR(r->keyframes[k].time_s, r->keyframes[k].frame_index / 10.0, 1e-9);
    if (k > 0) {
      EXPECT_GE(r->keyframes[k].overlap_with_previous, o.min_overlap - 0.05);
      EXPECT_LE(r->keyframes[k].overlap_with_previous, o.target_overlap + 0.01);
    }
  }
  EXPECT_EQ(SelectKeyframes(dir + "/missing.mp4", dir + "/kf2", o).status().code(),
            StatusCode::kNotFound);
  std::ofstream(dir + "/junk.mp4") << "not a video";
  EXPECT_FALSE(SelectKeyframes(dir + "/junk.mp4", dir + "/kf3", o).ok());
  fs::remove_all(dir);
}

}  // namespace
}  // namespace helimap::mapbuilder
