// The whole pipeline on a small synthetic nadir survey (real `colmap mapper`), its resume and
// bad-input behaviour, and the feature cache file.
#include "mapbuilder/pipeline.h"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "base/file_util.h"
#include "colmap_io/model.h"
#include "featuredb/package_reader.h"
#include "mapbuilder/feature_cache.h"
#include "mapbuilder/geo_registration.h"
#include "tests/skip_or_fail.h"

namespace helimap::mapbuilder {
namespace {
namespace fs = std::filesystem;

std::string TempDir(const std::string& name) {
  const std::string d =
      (fs::temp_directory_path() / ("helimap_mbp_" + name + "_" + std::to_string(::getpid())))
          .string();
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

TEST(FeatureCache, RoundTripAndCorruption) {
  const std::string dir = TempDir("cache");
  features::ImageFeatures f;
  f.info = features::DescriptorInfo{features::DescriptorType::kFloat32, 4, 16, 4};
  for (int i = 0; i < 5; ++i) {
    f.keypoints.push_back(cv::KeyPoint(1.5f * i, 2.0f, 3.0f, 45.0f, 0.1f * i, i, i % 2 ? 1 : -1));
  }
  f.descriptors = cv::Mat(5, 4, CV_32F);
  cv::randu(f.descriptors, -1.f, 1.f);
  ASSERT_TRUE(WriteFeatureFile(dir + "/a.hfeat", f).ok());
  auto back = ReadFeatureFile(dir + "/a.hfeat");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ASSERT_EQ(back->keypoints.size(), 5u);
  EXPECT_EQ(back->keypoints[3].pt, f.keypoints[3].pt);
  EXPECT_EQ(back->keypoints[3].octave, 3);
  EXPECT_EQ(back->keypoints[3].class_id, 1);
  EXPECT_EQ(cv::norm(back->descriptors, f.descriptors, cv::NORM_INF), 0.0);
  auto bytes = ReadFileToString(dir + "/a.hfeat");
  std::string flipped = *bytes;
  flipped[flipped.size() - 3] ^= 0x40;
  ASSERT_TRUE(WriteFileAtomically(dir + "/b.hfeat", flipped).ok());
  EXPECT_EQ(ReadFeatureFile(dir + "/b.hfeat").status().code(), StatusCode::kCorruption);
  ASSERT_TRUE(WriteFileAtomically(dir + "/c.hfeat", bytes->substr(0, bytes->size() - 10)).ok());
  EXPECT_EQ(ReadFeatureFile(dir + "/c.hfeat").status().code(), StatusCode::kCorruption);
  fs::remove_all(dir);
}

TEST(Pipeline, DefaultOptionsAndBadInput) {
  BuildOptions o = DefaultBuildOptions();
  EXPECT_FALSE(o.Check().ok());  // No input, no output.
  const std::string dir = TempDir("bad");
  o.images_dir = dir + "/images";
  o.out_package = dir + "/map.hmap";
  EXPECT_TRUE(o.Check().ok()) << o.Check().ToString();
  EXPECT_EQ(BuildMap(o).status().code(), StatusCode::kNotFound);
  fs::create_directories(o.images_dir);
  EXPECT_EQ(BuildMap(o).status().code(), StatusCode::kFailedPrecondition);
  // Two images, one unreadable: too few usable images, and the bad one is named.
  cv::Mat tex(240, 320, CV_8UC3);
  cv::randu(tex, 0, 255);
  cv::imwrite(o.images_dir + "/a.png", tex);
  std::ofstream(o.images_dir + "/b.png") << "garbage";
  auto r = BuildMap(o);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(r.status().message().find("usable images"), std::string::npos);
  EXPECT_FALSE(fs::exists(o.out_package));
  fs::remove_all(dir);
}

// A synthetic nadir survey of a flat textured ground: 3 strips of 6 views with small random
// tilts, rendered by the ground-to-image homography of each true camera. The altitude is
// `altitude_m` at the first view and climbs linearly by `climb_m` over the flight.
struct Survey {
  std::vector<Eigen::Vector3d> centres;  // World (x east, y north, z up), metres.
};

Survey RenderSurvey(const std::string& dir, double altitude_m = 5.0, double climb_m = 0.0) {
  const double gsd_tex = 0.004;  // Ground texture: 4 mm per pixel over 16 m x 12 m.
  const int tw = 4000, th = 3000;
  cv::Mat tex(th, tw, CV_8UC3);
  std::mt19937 rng(11);
  cv::randu(tex, 60, 200);
  cv::GaussianBlur(tex, tex, cv::Size(0, 0), 3.0);
  std::uniform_int_distribution<int> ux(0, tw), uy(0, th), ur(4, 40), uc(0, 255);
  for (int i = 0; i < 9000; ++i) {
    cv::circle(tex, {ux(rng), uy(rng)}, ur(rng), cv::Scalar(uc(rng), uc(rng), uc(rng)), -1,
               cv::LINE_AA);
  }
  const int w = 640, h = 480;
  const double f = 520.0;
  fs::create_directories(dir + "/images");
  std::ofstream(dir + "/cameras.json")
      << R"({"model":"PINHOLE","width":640,"height":480,"params":[520,520,320,240]})";
  Survey s;
  std::normal_distribution<double> tilt(0.0, 0.05);
  int index = 0;
  for (int strip = 0; strip < 3; ++strip) {
    for (int k = 0; k < 6; ++k) {
      const int kk = strip % 2 ? 5 - k : k;
      const Eigen::Vector3d c(4.5 + 1.4 * kk, 3.8 + 1.6 * strip,
                              altitude_m + climb_m * index / 17.0 + 0.1 * tilt(rng));
      // Nadir: camera x = east, y = south, z = down; then a small random tilt and yaw.
      Eigen::Matrix3d r_nadir;
      r_nadir << 1, 0, 0, 0, -1, 0, 0, 0, -1;
      const Eigen::Matrix3d r = (Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitX()) *
                                 Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitY()) *
                                 Eigen::AngleAxisd(3 * tilt(rng), Eigen::Vector3d::UnitZ()))
                                    .toRotationMatrix() *
                                r_nadir;
      const Eigen::Vector3d t = -r * c;
      // Image (COLMAP pixels) from ground (x, y, 0): K [r1 r2 t]; texture pixel u = x / gsd
      // (OpenCV convention centre 0), v = (12 - y) / gsd.
      Eigen::Matrix3d kmat;
      kmat << f, 0, 320, 0, f, 240, 0, 0, 1;
      Eigen::Matrix3d p;
      p.col(0) = r.col(0);
      p.col(1) = r.col(1);
      p.col(2) = t;
      Eigen::Matrix3d ground_from_tex;
      ground_from_tex << gsd_tex, 0, 0.5 * gsd_tex, 0, -gsd_tex, 12.0 - 0.5 * gsd_tex, 0, 0, 1;
      Eigen::Matrix3d shift;  // COLMAP -> OpenCV pixel convention for the output image.
      shift << 1, 0, -0.5, 0, 1, -0.5, 0, 0, 1;
      const Eigen::Matrix3d img_from_tex = shift * kmat * p * ground_from_tex;
      cv::Mat hm(3, 3, CV_64F);
      for (int a = 0; a < 3; ++a) {
        for (int b = 0; b < 3; ++b) hm.at<double>(a, b) = img_from_tex(a, b);
      }
      cv::Mat img;
      cv::warpPerspective(tex, img, hm, cv::Size(w, h), cv::INTER_LINEAR);
      char name[32];
      std::snprintf(name, sizeof(name), "%06d.png", index++);
      cv::imwrite(dir + "/images/" + name, img);
      s.centres.push_back(c);
    }
  }
  return s;
}

TEST(Pipeline, SyntheticSurveyEndToEndAndResume) {
  if (std::system("colmap help > /dev/null 2>&1") != 0)
    HELIMAP_SKIP_OR_FAIL("colmap not installed");
  const std::string dir = TempDir("survey");
  const Survey truth = RenderSurvey(dir);
  BuildOptions o = DefaultBuildOptions();
  o.images_dir = dir + "/images";
  o.out_package = dir + "/map.hmap";
  o.features.max_features = 2500;
  o.scale_hint.kind = geo::MetricScaleHint::Kind::kFlyingHeight;
  o.scale_hint.value_m = 5.0;
  auto r = BuildMap(o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->num_registered, 18);
  EXPECT_EQ(r->georef_method, "gravity+flying-height");
  EXPECT_LT(r->mean_reprojection_error_px, 1.0);
  EXPECT_GT(r->num_landmarks, 1000);
  EXPECT_TRUE(fs::exists(r->report_png_path));
  EXPECT_TRUE(fs::exists(r->report_json_path));
  // Camera centres after a similarity alignment to the truth: within 2 cm RMS.
  auto rec = colmap::ReadBinaryModel(r->work_dir + "/model_georef");
  ASSERT_TRUE(rec.ok());
  std::vector<Eigen::Vector3d> est, gt;
  for (const auto& [id, im] : rec->images) {
    const auto c = colmap::ImageCentre(im);
    est.push_back({c[0], c[1], c[2]});
    gt.push_back(truth.centres[static_cast<size_t>(std::stoi(im.name.substr(0, 6)))]);
  }
  auto align = geo::EstimateSim3Umeyama(est, gt);
  ASSERT_TRUE(align.ok());
  double sum = 0;
  for (size_t i = 0; i < est.size(); ++i) sum += (align->Apply(est[i]) - gt[i]).squaredNorm();
  const double rms = std::sqrt(sum / static_cast<double>(est.size()));
  EXPECT_LT(rms, 0.02) << "camera centre RMS " << rms << " m";
  // The flying-height hint made the map metric: scale within 3%.
  EXPECT_NEAR(align->scale, 1.0, 0.03);
  // The package holds every registered image, landmarks with tracks and descriptors.
  auto pkg = featuredb::PackageReader::Open(o.out_package);
  ASSERT_TRUE(pkg.ok()) << pkg.status().ToString();
  EXPECT_EQ(pkg->num_images(), 18u);
  EXPECT_EQ(static_cast<long long>(pkg->num_landmarks()), r->num_landmarks);
  EXPECT_GE(pkg->num_track_elements(), 2 * pkg->num_landmarks());
  // Re-running resumes: no stage before the package is recomputed.
  auto again = BuildMap(o);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  for (const auto& t : again->timings) {
    if (t.stage != "package" && t.stage != "report") {
      EXPECT_TRUE(t.resumed) << t.stage;
    }
  }
  EXPECT_EQ(again->num_registered, 18);
  fs::remove_all(dir);
}

// Caliterra's failure mode, reproduced with a known truth: the survey climbs (4 m -> 6 m, so the
// image scale changes along the flight) and the GPS altitude drifts upwards three times faster
// than the aircraft climbs, as a consumer receiver's altitude does. The geo-registered map must
// keep the camera heights that the images imply (not the GPS altitudes), stay level, and put the
// camera centres within the GPS horizontal noise. A free 7-DoF fit to the GPS (the plain fit) tilts
// the map towards the drifting altitudes and fails these bounds.
TEST(Pipeline, ClimbingSurveyKeepsTrueHeightsDespiteDriftingGpsAltitude) {
  if (std::system("colmap help > /dev/null 2>&1") != 0)
    HELIMAP_SKIP_OR_FAIL("colmap not installed");
  const std::string dir = TempDir("climb");
  const Survey truth = RenderSurvey(dir, /*altitude_m=*/4.0, /*climb_m=*/2.0);
  const geo::Geodetic origin{30.17, -98.09, 300.0};
  auto enu = geo::EnuConverter::Create(geo::Ellipsoid::Wgs84(), origin);
  ASSERT_TRUE(enu.ok());
  {
    std::mt19937 rng(5);
    std::normal_distribution<double> noise(0.0, 0.03);
    std::ofstream gps(dir + "/gps.csv");
    gps << "name,time_s,lat_deg,lon_deg,alt_m\n";
    gps.precision(12);
    for (size_t i = 0; i < truth.centres.size(); ++i) {
      Eigen::Vector3d g = truth.centres[i] + Eigen::Vector3d(noise(rng), noise(rng), 0.0);
      g.z() += 6.0 * static_cast<double>(i) / 17.0;  // Drift: +6 m while the truth climbs 2 m.
      const geo::Geodetic p = enu->FromEnu(g);
      char name[32];
      std::snprintf(name, sizeof(name), "%06zu.png", i);
      gps << name << "," << 2.0 * static_cast<double>(i) << "," << p.lat_deg << "," << p.lon_deg
          << "," << p.alt_m << "\n";
    }
  }
  BuildOptions o = DefaultBuildOptions();
  o.images_dir = dir + "/images";
  o.out_package = dir + "/map.hmap";
  o.features.max_features = 2500;
  o.enu_origin = origin;  // Map frame = ENU at the scene origin = the truth frame.
  o.georef.inlier_threshold_m = 1.0;
  o.georef.huber_scale_m = 0.1;
  auto r = BuildMap(o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->num_registered, 18);
  EXPECT_EQ(r->georef_method, "gps-sim3");
  EXPECT_LT(r->mean_reprojection_error_px, 1.0);
  EXPECT_LT(r->gps_rms_horizontal_m, 0.08);
  EXPECT_GT(r->gps_rms_vertical_m, 1.0);  // The drift stays a residual of the GPS, not the map.
  auto rec = colmap::ReadBinaryModel(r->work_dir + "/model_georef");
  ASSERT_TRUE(rec.ok());
  // The ground (z = 0 in the truth) is level in the map: landmark heights spread by the tiny
  // relief of the texture only, and no trend with x or y.
  std::vector<double> ground;
  Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
  Eigen::Vector3d atb = Eigen::Vector3d::Zero();
  for (const auto& [id, p] : rec->points3d) {
    ground.push_back(p.xyz[2]);
    const Eigen::Vector3d a(p.xyz[0], p.xyz[1], 1.0);
    ata += a * a.transpose();
    atb += a * p.xyz[2];
  }
  const Eigen::Vector3d plane = ata.ldlt().solve(atb);  // z = gx x + gy y + z0.
  EXPECT_LT(std::hypot(plane[0], plane[1]), std::tan(1.0 * M_PI / 180.0)) << "map tilted";
  std::nth_element(ground.begin(), ground.begin() + static_cast<long>(ground.size() / 2),
                   ground.end());
  const double ground_z = ground[ground.size() / 2];
  double worst_height = 0, sum_h2 = 0;
  for (const auto& [id, im] : rec->images) {
    const auto c = colmap::ImageCentre(im);
    const Eigen::Vector3d& t = truth.centres[static_cast<size_t>(std::stoi(im.name.substr(0, 6)))];
    worst_height = std::max(worst_height, std::abs((c[2] - ground_z) - t.z()));
    sum_h2 += std::pow(c[0] - t.x(), 2) + std::pow(c[1] - t.y(), 2);
  }
  // Heights 4..6 m recovered to 2.5 % (the GPS would say 4..12 m).
  EXPECT_LT(worst_height, 0.1) << "camera heights above the ground differ from the truth";
  EXPECT_LT(std::sqrt(sum_h2 / 18.0), 0.05) << "horizontal camera centres vs truth";
  fs::remove_all(dir);
}

}  // namespace
}  // namespace helimap::mapbuilder

namespace helimap::mapbuilder {
namespace {

// Two photographs of other ground (a texture the survey never saw) join the synthetic survey: the
// map cannot hold them. The build must name both with their reason, and --min-registered decides
// visibly: 1.0 fails (exit 3) and writes only <out>.incomplete.hmap; 0.8 accepts the same map.
TEST(Pipeline, ImagesLeftOutAreNamedAndMinRegisteredFailsTheBuild) {
  if (std::system("colmap help > /dev/null 2>&1") != 0)
    HELIMAP_SKIP_OR_FAIL("colmap not installed");
  const char* bin = std::getenv("HELIMAP_BIN_DIR");
  ASSERT_NE(bin, nullptr) << "HELIMAP_BIN_DIR is not set (run through ctest)";
  const std::string dir = TempDir("leftout");
  RenderSurvey(dir);
  std::mt19937 rng(5);
  for (const char* name : {"900000.png", "900001.png"}) {
    cv::Mat other(480, 640, CV_8UC3);
    cv::randu(other, 0, 255);
    cv::GaussianBlur(other, other, cv::Size(0, 0), 1.5);
    cv::imwrite(dir + "/images/" + name, other);
  }
  const std::string cmd = std::string(bin) + "/mapbuilder build --images " + dir +
                          "/images --out " + dir + "/map.hmap --flying-height 5 " +
                          "--max-features 2500 --min-registered ";
  const int strict =
      std::system((cmd + "1.0 > " + dir + "/out1.txt 2> " + dir + "/err1.txt").c_str());
  ASSERT_TRUE(WIFEXITED(strict));
  EXPECT_EQ(WEXITSTATUS(strict), 3);
  auto err = ReadFileToString(dir + "/err1.txt");
  ASSERT_TRUE(err.ok());
  EXPECT_NE(err->find("only 18 of 20 offered images are in the map"), std::string::npos) << *err;
  EXPECT_TRUE(fs::exists(dir + "/map.incomplete.hmap"));
  EXPECT_FALSE(fs::exists(dir + "/map.hmap"));
  auto summary = ReadFileToString(dir + "/out1.txt");
  ASSERT_TRUE(summary.ok());
  EXPECT_NE(summary->find("not in the map: 2 of 20 offered images"), std::string::npos) << *summary;
  // The report names each image left out and why.
  auto text = ReadFileToString(dir + "/map.hmap.work/report.json");
  ASSERT_TRUE(text.ok());
  const auto report = nlohmann::json::parse(*text);
  EXPECT_FALSE(report.at("complete").get<bool>());
  ASSERT_EQ(report.at("not_in_map").size(), 2u);
  for (const auto& e : report.at("not_in_map")) {
    const std::string name = e.at("name"), reason = e.at("reason");
    EXPECT_EQ(name.substr(0, 3), "900");
    EXPECT_TRUE(reason.find("no verified geometry") != std::string::npos ||
                reason.find("no pairs") != std::string::npos)
        << name << ": " << reason;
  }
  // The same map is accepted at 0.8, resumed (no stage before the package runs again).
  const int lenient = std::system((cmd + "0.8 > " + dir + "/out2.txt 2>&1").c_str());
  ASSERT_TRUE(WIFEXITED(lenient));
  EXPECT_EQ(WEXITSTATUS(lenient), 0);
  EXPECT_TRUE(fs::exists(dir + "/map.hmap"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace helimap::mapbuilder
