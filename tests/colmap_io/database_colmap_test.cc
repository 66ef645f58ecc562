// Compatibility of database.db with the real COLMAP 3.8:
//  - we read what `colmap database_creator`, `feature_extractor` and `exhaustive_matcher` write;
//  - COLMAP accepts a database we create: `matches_importer` verifies our matches and `mapper`
//    reconstructs our synthetic two-view scene, whose model we then read back.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "colmap_io/database.h"
#include "colmap_io/model.h"
#include "tests/colmap_io/test_util.h"
#include "tests/skip_or_fail.h"

namespace helimap::colmap {
namespace {

using testing::FindColmap;
using testing::RunColmap;
using testing::ScratchDir;
using testing::Tail;

using Vec3 = std::array<double, 3>;

Vec3 Sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3 Cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double Dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 Normalized(const Vec3& a) {
  const double n = std::sqrt(Dot(a, a));
  return {a[0] / n, a[1] / n, a[2] / n};
}
double AngleDeg(const Vec3& a, const Vec3& b) {
  return std::acos(std::clamp(Dot(Normalized(a), Normalized(b)), -1.0, 1.0)) * 180.0 / M_PI;
}

class ColmapDatabaseCompat : public ::testing::Test {
 protected:
  void SetUp() override {
    colmap_ = FindColmap();
    if (colmap_.empty()) {
      HELIMAP_SKIP_OR_FAIL(
          "colmap binary not found (PATH or $COLMAP_EXECUTABLE): skipping the database "
          "compatibility tests");
    }
  }
  void Run(const std::string& args, const ScratchDir& dir, const std::string& tag) {
    const std::string log = dir / (tag + ".log");
    const int rc = RunColmap(colmap_, args, log);
    ASSERT_EQ(rc, 0) << "colmap " << tag << " failed:\n" << Tail(log);
  }
  std::string colmap_;
};

// A smooth random texture (sum of Gaussian blobs), sampled with an offset, as an 8-bit PGM.
void WriteTexturePgm(const std::string& path, int width, int height, double dx, double dy) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  struct Blob {
    double x, y, s, a;
  };
  std::vector<Blob> blobs;
  for (int i = 0; i < 400; ++i) {
    blobs.push_back({u(rng) * (width + 60) - 30, u(rng) * (height + 60) - 30, 2.0 + 6.0 * u(rng),
                     u(rng) > 0.5 ? 1.0 : -1.0});
  }
  std::ofstream out(path, std::ios::binary);
  out << "P5\n" << width << " " << height << "\n255\n";
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      double v = 128.0;
      for (const Blob& b : blobs) {
        const double ex = x + dx - b.x, ey = y + dy - b.y;
        const double d2 = ex * ex + ey * ey;
        if (d2 < 16 * b.s * b.s) v += 90.0 * b.a * std::exp(-d2 / (2 * b.s * b.s));
      }
      out.put(static_cast<char>(std::clamp(v, 0.0, 255.0)));
    }
  }
}

TEST_F(ColmapDatabaseCompat, ReadsWhatColmapWrites) {
  ScratchDir dir("db_colmap_written");
  const std::string db_path = dir / "database.db";
  // An empty database from database_creator opens and accepts our rows.
  Run("database_creator --database_path '" + db_path + "'", dir, "database_creator");
  {
    auto db = Database::Open(db_path);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    EXPECT_EQ(*db->NumCameras(), 0u);
    EXPECT_EQ(*db->NumImages(), 0u);
  }
  std::filesystem::remove(db_path);

  // Two views of one texture, the second shifted by (12, 7) pixels.
  constexpr double kDx = 12.0, kDy = 7.0;
  std::filesystem::create_directories(dir / "images");
  WriteTexturePgm(dir / "images/a.pgm", 320, 240, 0.0, 0.0);
  WriteTexturePgm(dir / "images/b.pgm", 320, 240, kDx, kDy);
  Run("feature_extractor --database_path '" + db_path + "' --image_path '" + (dir / "images") +
          "' --ImageReader.camera_model SIMPLE_PINHOLE --ImageReader.single_camera 1 "
          "--SiftExtraction.use_gpu 0 --SiftExtraction.num_threads 1",
      dir, "feature_extractor");
  Run("exhaustive_matcher --database_path '" + db_path +
          "' --SiftMatching.use_gpu 0 --SiftMatching.num_threads 1",
      dir, "exhaustive_matcher");

  auto db = Database::Open(db_path, /*read_only=*/true);
  ASSERT_TRUE(db.ok()) << db.status().ToString();
  auto cams = db->ReadCameras();
  ASSERT_TRUE(cams.ok()) << cams.status().ToString();
  ASSERT_EQ(cams->size(), 1u);
  const Camera& cam = cams->begin()->second;
  EXPECT_EQ(cam.model_id, CameraModelId::kSimplePinhole);
  EXPECT_EQ(cam.width, 320u);
  EXPECT_EQ(cam.height, 240u);
  EXPECT_DOUBLE_EQ(cam.params[1], 160.0);  // cx: COLMAP's pixel convention, width / 2.

  auto a = db->ReadImageByName("a.pgm");
  auto b = db->ReadImageByName("b.pgm");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->camera_id, cam.camera_id);
  auto kpa = db->ReadKeypoints(a->image_id);
  auto kpb = db->ReadKeypoints(b->image_id);
  ASSERT_TRUE(kpa.ok()) << kpa.status().ToString();
  ASSERT_TRUE(kpb.ok());
  EXPECT_EQ(kpa->cols, 6u);  // COLMAP 3.8 stores affine keypoints.
  EXPECT_GT(kpa->rows, 50u);
  auto desc = db->ReadDescriptors(a->image_id);
  ASSERT_TRUE(desc.ok());
  EXPECT_EQ(desc->rows, kpa->rows);
  EXPECT_EQ(desc->cols, 128u);
  EXPECT_EQ(*db->NumKeypoints(), uint64_t{kpa->rows} + kpb->rows);

  auto matches = db->ReadMatches(a->image_id, b->image_id);
  ASSERT_TRUE(matches.ok()) << matches.status().ToString();
  auto tvg = db->ReadTwoViewGeometry(a->image_id, b->image_id);
  ASSERT_TRUE(tvg.ok()) << tvg.status().ToString();
  EXPECT_NE(tvg->config, TwoViewConfig::kUndefined);
  ASSERT_GT(tvg->inlier_matches.size(), 30u);
  EXPECT_LE(tvg->inlier_matches.size(), matches->size());
  // The inliers follow the known shift: a point at p in image a is at p - (dx, dy) in b.
  size_t consistent = 0;
  for (const FeatureMatch& m : tvg->inlier_matches) {
    ASSERT_LT(m.point2d_idx1, kpa->rows);
    ASSERT_LT(m.point2d_idx2, kpb->rows);
    const double ex = kpa->at(m.point2d_idx1, 0) - kDx - kpb->at(m.point2d_idx2, 0);
    const double ey = kpa->at(m.point2d_idx1, 1) - kDy - kpb->at(m.point2d_idx2, 1);
    consistent += std::hypot(ex, ey) < 1.5 ? 1 : 0;
  }
  EXPECT_GE(consistent, tvg->inlier_matches.size() * 95 / 100);
  // Read from the other side, the indices swap.
  auto swapped = db->ReadTwoViewGeometry(b->image_id, a->image_id);
  ASSERT_TRUE(swapped.ok());
  EXPECT_EQ(swapped->inlier_matches[0].point2d_idx1, tvg->inlier_matches[0].point2d_idx2);
  EXPECT_EQ(*db->NumVerifiedPairs(), 1u);
}

// A synthetic two-view scene written by us, then verified and reconstructed by COLMAP.
TEST_F(ColmapDatabaseCompat, ColmapVerifiesAndReconstructsOurDatabase) {
  ScratchDir dir("db_ours_to_colmap");
  const std::string db_path = dir / "database.db";
  constexpr double kF = 600.0, kCx = 400.0, kCy = 300.0;
  constexpr int kWidth = 800, kHeight = 600;
  // Camera 1 at the origin looking down +z; camera 2 at (4, 0, 0) looking at (0, 0, 11).
  const Vec3 c2 = {4.0, 0.0, 0.0};
  const Vec3 z2 = Normalized(Sub({0.0, 0.0, 11.0}, c2));
  const Vec3 x2 = Normalized(Cross({0.0, 1.0, 0.0}, z2));
  const Vec3 y2 = Cross(z2, x2);
  const std::array<Vec3, 3> r2 = {x2, y2, z2};  // Rows of R (cam2_from_world).
  const Vec3 t2 = {-Dot(x2, c2), -Dot(y2, c2), -Dot(z2, c2)};

  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.3);
  KeypointMatrix k1{0, 2, {}}, k2{0, 2, {}};
  while (k1.rows < 400) {
    const Vec3 p = {u(rng) * 8 - 4, u(rng) * 6 - 3, 8 + u(rng) * 6};
    const Vec3 q = {Dot(r2[0], p) + t2[0], Dot(r2[1], p) + t2[1], Dot(r2[2], p) + t2[2]};
    const double u1 = kF * p[0] / p[2] + kCx, v1 = kF * p[1] / p[2] + kCy;
    const double u2 = kF * q[0] / q[2] + kCx, v2 = kF * q[1] / q[2] + kCy;
    if (u1 < 5 || u1 > kWidth - 5 || v1 < 5 || v1 > kHeight - 5 || u2 < 5 || u2 > kWidth - 5 ||
        v2 < 5 || v2 > kHeight - 5) {
      continue;
    }
    k1.data.insert(k1.data.end(),
                   {static_cast<float>(u1 + noise(rng)), static_cast<float>(v1 + noise(rng))});
    k2.data.insert(k2.data.end(),
                   {static_cast<float>(u2 + noise(rng)), static_cast<float>(v2 + noise(rng))});
    ++k1.rows;
    ++k2.rows;
  }
  // Matches: keypoint i <-> i, except 40 deliberate outliers i <-> (i + 200) mod 400.
  std::vector<FeatureMatch> matches;
  std::vector<bool> outlier(400, false);
  for (uint32_t i = 0; i < 400; ++i) {
    outlier[i] = i % 10 == 3;
    matches.push_back({i, outlier[i] ? (i + 200) % 400 : i});
  }
  uint32_t id1 = 0, id2 = 0;
  {
    auto db = Database::Create(db_path);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    ASSERT_TRUE(db->BeginTransaction().ok());
    const uint32_t cam =
        *db->AddCamera(Camera{0, CameraModelId::kSimplePinhole, kWidth, kHeight, {kF, kCx, kCy}},
                       /*prior_focal_length=*/true);
    DatabaseImage im1, im2;
    im1.name = "view1.png";
    im1.camera_id = cam;
    im2.name = "view2.png";
    im2.camera_id = cam;
    id1 = *db->AddImage(im1);
    id2 = *db->AddImage(im2);
    ASSERT_TRUE(db->WriteKeypoints(id1, k1).ok());
    ASSERT_TRUE(db->WriteKeypoints(id2, k2).ok());
    DescriptorMatrix d{400, 128, std::vector<uint8_t>(400 * 128)};
    for (auto& v : d.data) v = static_cast<uint8_t>(rng());
    ASSERT_TRUE(db->WriteDescriptors(id1, d).ok());
    ASSERT_TRUE(db->WriteDescriptors(id2, d).ok());
    // Written from the larger id's side on purpose: the swap must be what COLMAP expects.
    std::vector<FeatureMatch> reversed;
    for (const FeatureMatch& m : matches) reversed.push_back({m.point2d_idx2, m.point2d_idx1});
    ASSERT_TRUE(db->WriteMatches(id2, id1, reversed).ok());
    ASSERT_TRUE(db->CommitTransaction().ok());
  }
  {
    std::ofstream pairs(dir / "pairs.txt");
    pairs << "view1.png view2.png\n";
  }
  Run("matches_importer --database_path '" + db_path + "' --match_list_path '" +
          (dir / "pairs.txt") +
          "' --match_type pairs --SiftMatching.use_gpu 0 --SiftMatching.num_threads 1",
      dir, "matches_importer");
  {
    auto db = Database::Open(db_path, /*read_only=*/true);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    auto tvg = db->ReadTwoViewGeometry(id1, id2);
    ASSERT_TRUE(tvg.ok()) << tvg.status().ToString();
    EXPECT_EQ(tvg->config, TwoViewConfig::kCalibrated);
    EXPECT_GE(tvg->inlier_matches.size(), 340u);  // 360 true matches.
    size_t wrong = 0;
    for (const FeatureMatch& m : tvg->inlier_matches) {
      wrong += (m.point2d_idx1 != m.point2d_idx2) ? 1 : 0;
    }
    EXPECT_LE(wrong, 4u) << "outliers accepted as inliers";
    // E is an essential matrix: x2^T E x1 ~ 0 on normalized coordinates of true matches.
    double max_residual = 0;
    for (uint32_t i = 0; i < 400; i += 7) {
      if (outlier[i]) continue;
      const Vec3 x1 = {(k1.at(i, 0) - kCx) / kF, (k1.at(i, 1) - kCy) / kF, 1.0};
      const Vec3 x2 = {(k2.at(i, 0) - kCx) / kF, (k2.at(i, 1) - kCy) / kF, 1.0};
      const Vec3 ex = {Dot({tvg->E[0], tvg->E[1], tvg->E[2]}, x1),
                       Dot({tvg->E[3], tvg->E[4], tvg->E[5]}, x1),
                       Dot({tvg->E[6], tvg->E[7], tvg->E[8]}, x1)};
      max_residual = std::max(max_residual, std::abs(Dot(x2, ex)) / std::sqrt(Dot(ex, ex)));
    }
    EXPECT_LT(max_residual, 5.0 / kF) << "E from COLMAP read with the wrong layout?";
  }

  std::filesystem::create_directories(dir / "images");
  std::filesystem::create_directories(dir / "sparse");
  Run("mapper --database_path '" + db_path + "' --image_path '" + (dir / "images") +
          "' --output_path '" + (dir / "sparse") +
          "' --Mapper.num_threads 1 --Mapper.min_model_size 2",
      dir, "mapper");
  auto rec = ReadBinaryModel(dir / "sparse/0");
  ASSERT_TRUE(rec.ok()) << rec.status().ToString();
  ASSERT_EQ(NumRegisteredImages(*rec), 2u);
  EXPECT_GE(rec->points3d.size(), 300u);
  EXPECT_LT(MeanReprojectionError(*rec), 1.0);
  const Image& m1 = rec->images.at(id1);
  const Image& m2 = rec->images.at(id2);
  EXPECT_EQ(m1.name, "view1.png");
  EXPECT_EQ(m2.points2d.size(), 400u);
  // Relative pose cam2_from_cam1 against the truth (invariant to the model's similarity gauge).
  const auto ra = RotationMatrixFromQuaternion(m1.qvec);
  const auto rb = RotationMatrixFromQuaternion(m2.qvec);
  // R_rel = Rb * Ra^T; compare its columns with the true R2 (R1 = I).
  double max_angle = 0;
  for (int c = 0; c < 3; ++c) {
    Vec3 col;
    for (int r = 0; r < 3; ++r) {
      col[r] = rb[3 * r + 0] * ra[3 * c + 0] + rb[3 * r + 1] * ra[3 * c + 1] +
               rb[3 * r + 2] * ra[3 * c + 2];
    }
    const Vec3 truth = {r2[0][c], r2[1][c], r2[2][c]};
    max_angle = std::max(max_angle, AngleDeg(col, truth));
  }
  EXPECT_LT(max_angle, 1.0);
  // Baseline direction: t_rel = tb - R_rel ta, which is t2 (t1 = 0) up to scale.
  Vec3 t_rel;
  for (int r = 0; r < 3; ++r) {
    double s = 0;
    for (int c = 0; c < 3; ++c) {
      const double rr = rb[3 * r + 0] * ra[3 * c + 0] + rb[3 * r + 1] * ra[3 * c + 1] +
                        rb[3 * r + 2] * ra[3 * c + 2];
      s += rr * m1.tvec[c];
    }
    t_rel[r] = m2.tvec[r] - s;
  }
  EXPECT_LT(AngleDeg(t_rel, t2), 2.0);
}

}  // namespace
}  // namespace helimap::colmap
