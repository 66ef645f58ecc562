// Pair selection, geometric verification and the COLMAP subprocess runner.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>

#include "mapbuilder/colmap_runner.h"
#include "mapbuilder/geometric_verification.h"
#include "mapbuilder/pair_selection.h"

namespace helimap::mapbuilder {
namespace {
namespace fs = std::filesystem;

TEST(PairSelection, DefaultsPassCheck) {
  EXPECT_TRUE(PairSelectionOptions().Check().ok());
  EXPECT_TRUE(VerificationOptions().Check().ok());
  EXPECT_TRUE(MapperOptions().Check().ok());
  EXPECT_TRUE(SubprocessOptions().Check().ok());
  MapperOptions m;
  m.init_min_tri_angle_deg = 0;
  EXPECT_FALSE(m.Check().ok());
  EXPECT_FALSE(PairStrategyFromName("all").ok());
}

TEST(PairSelection, ExhaustiveSequentialAndAuto) {
  PairSelectionInput in;
  in.num_images = 10;
  PairSelectionOptions o;
  auto r = SelectPairs(in, o);  // Auto, small set: exhaustive.
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->strategy_used, PairStrategy::kExhaustive);
  EXPECT_EQ(r->pairs.size(), 45u);
  in.num_images = 100;
  in.is_video = true;
  o.sequential_overlap = 3;
  r = SelectPairs(in, o);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->strategy_used, PairStrategy::kSequential);
  EXPECT_EQ(r->pairs.size(), 99u + 98u + 97u);
  for (const auto& [i, j] : r->pairs) {
    EXPECT_LT(i, j);
    EXPECT_LE(j - i, 3);
  }
  // The same video with telemetry on most frames: a lawnmower of 4 lines of 25 frames, paired
  // spatially, so frames of neighbouring lines (far apart in time) meet; also below
  // exhaustive_max_images, where exhaustive would pair frames that cannot overlap.
  for (int i = 0; i < 100; ++i) {
    const int line = i / 25;
    const int along = line % 2 == 0 ? i % 25 : 24 - i % 25;
    in.positions.push_back(Eigen::Vector3d(3.0 * line, 1.0 * along, 10.0));
  }
  in.positions[7].reset();  // A frame without telemetry does not change the rule.
  r = SelectPairs(in, o);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->strategy_used, PairStrategy::kSpatial);
  int across_lines = 0;
  for (const auto& [i, j] : r->pairs) across_lines += i / 25 != j / 25 && j - i > 3 ? 1 : 0;
  EXPECT_GT(across_lines, 40);
  in.num_images = 30;
  in.positions.resize(30);
  r = SelectPairs(in, o);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->strategy_used, PairStrategy::kSpatial);
  // Too few frames for the k nearest: exhaustive, as without telemetry.
  in.num_images = 12;
  in.positions.resize(12);
  r = SelectPairs(in, o);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->strategy_used, PairStrategy::kExhaustive);
  // Telemetry on under half the frames: the video rules.
  in.num_images = 100;
  in.positions.assign(100, std::nullopt);
  for (int i = 0; i < 40; ++i) in.positions[static_cast<size_t>(i)] = Eigen::Vector3d(i, 0, 10);
  r = SelectPairs(in, o);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->strategy_used, PairStrategy::kSequential);
}

TEST(PairSelection, SpatialPicksNearestByGps) {
  // A 10 x 10 grid of positions 10 m apart, in a shuffled order.
  PairSelectionInput in;
  in.num_images = 100;
  std::vector<int> perm(100);
  for (int i = 0; i < 100; ++i) perm[static_cast<size_t>(i)] = (i * 37) % 100;
  for (int i = 0; i < 100; ++i) {
    const int g = perm[static_cast<size_t>(i)];
    in.positions.push_back(Eigen::Vector3d(10.0 * (g % 10), 10.0 * (g / 10), 50.0 + i % 7));
  }
  PairSelectionOptions o;
  o.spatial_num_neighbors = 4;
  o.spatial_sequential_overlap = 0;
  auto r = SelectPairs(in, o);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->strategy_used, PairStrategy::kSpatial);
  // Every grid edge (10 m) is selected; nothing farther than two steps (corner and border images
  // have fewer than 4 edge neighbours and take a diagonal or a second-step one).
  int edges = 0;
  for (const auto& [i, j] : r->pairs) {
    const double d = (in.positions[static_cast<size_t>(i)]->head<2>() -
                      in.positions[static_cast<size_t>(j)]->head<2>())
                         .norm();
    EXPECT_LE(d, 20.0 + 1e-9);
    edges += std::abs(d - 10.0) < 1e-9 ? 1 : 0;
  }
  EXPECT_EQ(edges, 180);
  EXPECT_LT(r->pairs.size(), 230u);
  in.positions.clear();
  o.strategy = PairStrategy::kSpatial;
  EXPECT_FALSE(SelectPairs(in, o).ok());
}

TEST(PairSelection, RetrievalFindsImagesOfTheSamePlace) {
  // Three "places", each with its own descriptor distribution, four images each.
  std::mt19937 rng(2);
  std::normal_distribution<float> noise(0.f, 0.05f);
  std::vector<cv::Mat> centres;
  for (int p = 0; p < 3; ++p) {
    cv::Mat c(60, 16, CV_32F);
    cv::randu(c, 0.f, 1.f);
    centres.push_back(c);
  }
  PairSelectionInput in;
  in.num_images = 12;
  for (int i = 0; i < 12; ++i) {
    cv::Mat d = centres[static_cast<size_t>(i % 3)].clone();
    for (int r = 0; r < d.rows; ++r) {
      for (int c = 0; c < d.cols; ++c) d.at<float>(r, c) += noise(rng);
    }
    in.descriptors.push_back(d);
  }
  PairSelectionOptions o;
  o.strategy = PairStrategy::kRetrieval;
  o.retrieval_num_neighbors = 3;
  o.retrieval_vocabulary_size = 64;
  auto r = SelectPairs(in, o);
  ASSERT_TRUE(r.ok());
  int same = 0, other = 0;
  for (const auto& [i, j] : r->pairs) (i % 3 == j % 3 ? same : other)++;
  EXPECT_EQ(same, 18);   // All C(4,2) * 3 same-place pairs.
  EXPECT_LE(other, 11);  // Only the i, i+1 name neighbours.
}

// Two views of random 3-D points with relief, with outliers among the matches.
TEST(Verification, KeepsEpipolarInliersAndRejectsRandomMatches) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-4, 4), z(-0.8, 0.8);
  const double f = 500, cx = 320, cy = 240;
  cv::Mat k = (cv::Mat_<double>(3, 3) << f, 0, cx, 0, f, cy, 0, 0, 1);
  std::vector<cv::Point2f> p1, p2;
  for (int i = 0; i < 300; ++i) {
    const double x = u(rng), y = u(rng), h = z(rng);
    // Camera 1 at (0,0,10) looking down (z forward = world -z), camera 2 at (1.5,0.3,10).
    const double d = 10.0 - h;
    p1.push_back(
        cv::Point2f(static_cast<float>(f * x / d + cx), static_cast<float>(f * -y / d + cy)));
    p2.push_back(cv::Point2f(static_cast<float>(f * (x - 1.5) / d + cx),
                             static_cast<float>(f * -(y - 0.3) / d + cy)));
  }
  std::vector<std::pair<int, int>> matches;
  for (int i = 0; i < 300; ++i) matches.push_back({i, i});
  std::uniform_int_distribution<int> pick(0, 299);
  for (int i = 0; i < 60; ++i) matches.push_back({pick(rng), pick(rng)});  // Outliers.
  VerificationOptions o;
  const VerifiedPair v = VerifyPair(p1, p2, matches, k, k, o);
  EXPECT_EQ(v.config, VerifiedConfig::kCalibrated);  // Relief: not explained by one homography.
  int true_in = 0;
  for (const auto& [a, b] : v.inliers) true_in += a == b ? 1 : 0;
  EXPECT_GE(true_in, 290);
  EXPECT_LE(static_cast<int>(v.inliers.size()) - true_in, 8);
  EXPECT_NE(v.E[0] + v.E[1] + v.E[4], 0.0);
  // Only random matches: degenerate.
  std::vector<std::pair<int, int>> random;
  for (int i = 0; i < 200; ++i) random.push_back({pick(rng), pick(rng)});
  EXPECT_EQ(VerifyPair(p1, p2, random, k, k, o).config, VerifiedConfig::kDegenerate);
  // Out-of-range indices never crash.
  EXPECT_EQ(VerifyPair(p1, p2, {{0, 5000}}, k, k, o).config, VerifiedConfig::kDegenerate);
}

TEST(Verification, FlatGroundIsPlanar) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-4, 4);
  std::vector<cv::Point2f> p1, p2;
  std::vector<std::pair<int, int>> m;
  for (int i = 0; i < 200; ++i) {
    const double x = u(rng), y = u(rng);
    p1.push_back(cv::Point2f(static_cast<float>(50 * x + 320), static_cast<float>(50 * y + 240)));
    p2.push_back(
        cv::Point2f(static_cast<float>(50 * (x - 1) + 320), static_cast<float>(50 * y + 240)));
    m.push_back({i, i});
  }
  const VerifiedPair v = VerifyPair(p1, p2, m, cv::Mat(), cv::Mat(), VerificationOptions());
  EXPECT_EQ(v.config, VerifiedConfig::kPlanar);
  EXPECT_GE(v.num_h_inliers, 195);
}

TEST(ColmapRunner, CapturesOutputExitCodeAndTimeout) {
  const std::string log =
      (fs::temp_directory_path() / ("mb_runner_" + std::to_string(::getpid()) + ".log")).string();
  fs::remove(log);
  SubprocessOptions o;
  o.log_path = log;
  std::vector<std::string> lines;
  o.on_line = [&](const std::string& l) { lines.push_back(l); };
  auto r = RunSubprocess({"sh", "-c", "echo one; echo two >&2; exit 3"}, o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->exit_code, 3);
  EXPECT_FALSE(r->timed_out);
  EXPECT_EQ(lines.size(), 2u);
  std::ifstream in(log);
  std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(all.find("one"), std::string::npos);
  EXPECT_NE(all.find("two"), std::string::npos);
  o.timeout_s = 0.5;
  o.on_line = nullptr;
  auto slow = RunSubprocess({"sh", "-c", "sleep 30"}, o);
  ASSERT_TRUE(slow.ok());
  EXPECT_TRUE(slow->timed_out);
  EXPECT_LT(slow->wall_time_s, 5.0);
  auto crash = RunSubprocess({"sh", "-c", "kill -SEGV $$"}, o);
  ASSERT_TRUE(crash.ok());
  EXPECT_EQ(crash->signal, 11);
  EXPECT_EQ(RunSubprocess({"no-such-program-xyz"}, o).status().code(), StatusCode::kNotFound);
  fs::remove(log);
}

TEST(ColmapRunner, MapperErrorsAreClear) {
  const std::string dir =
      (fs::temp_directory_path() / ("mb_mapper_" + std::to_string(::getpid()))).string();
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ofstream(dir + "/database.db") << "";
  MapperOptions o;
  o.colmap_executable = "no-such-colmap-xyz";
  auto missing = RunColmapMapper(dir + "/database.db", dir, dir + "/out", dir + "/log", 3, o);
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  // A "COLMAP" that exits non-zero: the error quotes its output and names the log.
  const std::string fake = dir + "/fake_colmap.sh";
  std::ofstream(fake) << "#!/bin/sh\necho 'ERROR: failed to create sparse model'\nexit 1\n";
  fs::permissions(fake, fs::perms::owner_all);
  o.colmap_executable = fake;
  auto failed = RunColmapMapper(dir + "/database.db", dir, dir + "/out", dir + "/log", 3, o);
  ASSERT_FALSE(failed.ok());
  EXPECT_EQ(failed.status().code(), StatusCode::kExternalError);
  EXPECT_NE(failed.status().message().find("failed to create sparse model"), std::string::npos);
  EXPECT_NE(failed.status().message().find(dir + "/log"), std::string::npos);
  // Exit 0 but no model.
  std::ofstream(fake) << "#!/bin/sh\necho 'Registering image #1 (1)'\nexit 0\n";
  auto empty = RunColmapMapper(dir + "/database.db", dir, dir + "/out", dir + "/log", 3, o);
  ASSERT_FALSE(empty.ok());
  EXPECT_NE(empty.status().message().find("no model"), std::string::npos);
  // Two models: the larger comes first.
  for (const auto& [n, count] : std::vector<std::pair<int, uint64_t>>{{0, 4}, {1, 9}}) {
    const std::string m = dir + "/out/" + std::to_string(n);
    fs::create_directories(m);
    std::ofstream(m + "/cameras.bin") << "";
    std::ofstream(m + "/points3D.bin") << "";
    std::ofstream img(m + "/images.bin", std::ios::binary);
    img.write(reinterpret_cast<const char*>(&count), sizeof(count));
  }
  auto two = RunColmapMapper(dir + "/database.db", dir, dir + "/out", dir + "/log", 3, o);
  ASSERT_TRUE(two.ok()) << two.status().ToString();
  ASSERT_EQ(two->models.size(), 2u);
  EXPECT_EQ(two->models[0].index, 1);
  EXPECT_EQ(two->models[0].num_images, 9);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace helimap::mapbuilder
