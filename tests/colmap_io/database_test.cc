// Unit tests of the database.db reader/writer: schema, round trips of every table, pair ids,
// pair order, transactions and corrupted rows/files. No colmap binary needed.
#include "colmap_io/database.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cmath>
#include <filesystem>
#include <random>

#include "base/file_util.h"
#include "tests/colmap_io/test_util.h"

namespace helimap::colmap {
namespace {

using testing::ScratchDir;

// Runs raw SQL on a database file (to corrupt rows on purpose).
void RawSql(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  char* err = nullptr;
  const int rc = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err);
  const std::string msg = err ? err : "";
  sqlite3_free(err);
  sqlite3_close(db);
  ASSERT_EQ(rc, SQLITE_OK) << sql << ": " << msg;
}

Camera OpenCvCamera() {
  return Camera{0,
                CameraModelId::kOpenCv,
                1600,
                1200,
                {1200.5, 1201.25, 800.5, 600.25, -0.01, 0.002, 1e-4, -2e-4}};
}

TEST(ColmapDatabase, PairIdMatchesColmap) {
  EXPECT_EQ(PairId(1, 2), 2147483647ull + 2);
  EXPECT_EQ(PairId(2, 1), PairId(1, 2));
  EXPECT_EQ(PairId(7, 3), 2147483647ull * 3 + 7);
  for (uint32_t a : {1u, 2u, 1000u, 2147483646u}) {
    for (uint32_t b : {1u, 5u, 77777u, 2147483645u}) {
      if (a == b) continue;
      const auto [i, j] = ImageIdsFromPairId(PairId(a, b));
      EXPECT_EQ(i, std::min(a, b));
      EXPECT_EQ(j, std::max(a, b));
    }
  }
  EXPECT_TRUE(ShouldSwapImagePair(5, 2));
  EXPECT_FALSE(ShouldSwapImagePair(2, 5));
}

TEST(ColmapDatabase, CreateWritesColmapSchema) {
  ScratchDir dir("db_schema");
  const std::string path = dir / "database.db";
  {
    auto db = Database::Create(path);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    EXPECT_EQ(*db->NumImages(), 0u);
    EXPECT_EQ(*db->NumKeypoints(), 0u);
    EXPECT_EQ(*db->NumInlierMatches(), 0u);
  }
  // The stored schema names every table, the image_id CHECK and the unique name index.
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open_v2(path.c_str(), &raw, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* stmt = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(raw, "SELECT name, sql FROM sqlite_master", -1, &stmt, nullptr),
            SQLITE_OK);
  std::map<std::string, std::string> objects;
  while (sqlite3_step(stmt) == SQLITE_ROW) {
    const unsigned char* sql = sqlite3_column_text(stmt, 1);
    objects[reinterpret_cast<const char*>(sqlite3_column_text(stmt, 0))] =
        sql ? reinterpret_cast<const char*>(sql) : "";
  }
  sqlite3_finalize(stmt);
  sqlite3_close(raw);
  for (const char* t : {"cameras", "images", "keypoints", "descriptors", "matches",
                        "two_view_geometries", "index_name", "sqlite_sequence"}) {
    EXPECT_EQ(objects.count(t), 1u) << t;
  }
  EXPECT_NE(objects["images"].find("image_id < 2147483647"), std::string::npos);
  EXPECT_NE(objects["keypoints"].find("ON DELETE CASCADE"), std::string::npos);
  // Create refuses to overwrite.
  EXPECT_EQ(Database::Create(path).status().code(), StatusCode::kFailedPrecondition);
}

TEST(ColmapDatabase, CamerasAndImagesRoundTrip) {
  ScratchDir dir("db_cams");
  auto db = Database::Create(dir / "database.db");
  ASSERT_TRUE(db.ok());
  auto c1 = db->AddCamera(OpenCvCamera(), /*prior_focal_length=*/true);
  ASSERT_TRUE(c1.ok()) << c1.status().ToString();
  EXPECT_EQ(*c1, 1u);
  Camera explicit_id{7, CameraModelId::kSimpleRadial, 640, 480, {500, 320, 240, 0.01}};
  ASSERT_EQ(*db->AddCamera(explicit_id), 7u);
  EXPECT_FALSE(db->AddCamera(explicit_id).ok());  // Id taken.
  Camera wrong = OpenCvCamera();
  wrong.params.pop_back();
  EXPECT_EQ(db->AddCamera(wrong).status().code(), StatusCode::kInvalidArgument);

  auto cams = db->ReadCameras();
  ASSERT_TRUE(cams.ok());
  ASSERT_EQ(cams->size(), 2u);
  Camera expected = OpenCvCamera();
  expected.camera_id = 1;
  EXPECT_EQ(cams->at(1), expected);
  EXPECT_EQ(cams->at(7), explicit_id);
  EXPECT_TRUE(*db->ReadCameraPriorFocalLength(1));
  EXPECT_FALSE(*db->ReadCameraPriorFocalLength(7));
  explicit_id.params[0] = 510;
  ASSERT_TRUE(db->UpdateCamera(explicit_id, true).ok());
  EXPECT_EQ(db->ReadCamera(7)->params[0], 510);
  EXPECT_EQ(db->ReadCamera(3).status().code(), StatusCode::kNotFound);

  DatabaseImage a;
  a.name = "a.png";
  a.camera_id = 1;
  a.prior_t = {37.5, -122.25, 120.0};
  DatabaseImage b;
  b.name = "sub/b.png";
  b.camera_id = 7;
  ASSERT_EQ(*db->AddImage(a), 1u);
  ASSERT_EQ(*db->AddImage(b), 2u);
  DatabaseImage dup = b;
  EXPECT_FALSE(db->AddImage(dup).ok());  // Name is UNIQUE.
  DatabaseImage orphan;
  orphan.name = "c.png";
  orphan.camera_id = 99;
  EXPECT_FALSE(db->AddImage(orphan).ok());  // Foreign key to cameras.
  DatabaseImage bad_id;
  bad_id.image_id = 2147483647u;
  bad_id.name = "d.png";
  bad_id.camera_id = 1;
  EXPECT_EQ(db->AddImage(bad_id).status().code(), StatusCode::kInvalidArgument);

  auto images = db->ReadImages();
  ASSERT_TRUE(images.ok());
  ASSERT_EQ(images->size(), 2u);
  EXPECT_EQ((*images)[0].name, "a.png");
  EXPECT_TRUE((*images)[0].has_prior_t());
  EXPECT_EQ((*images)[0].prior_t[1], -122.25);
  EXPECT_TRUE(std::isnan((*images)[0].prior_q[0]));
  EXPECT_FALSE((*images)[1].has_prior_t());
  auto by_name = db->ReadImageByName("sub/b.png");
  ASSERT_TRUE(by_name.ok());
  EXPECT_EQ(by_name->image_id, 2u);
  EXPECT_EQ(by_name->camera_id, 7u);
  EXPECT_EQ(db->ReadImageByName("zzz").status().code(), StatusCode::kNotFound);
  b.image_id = 2;
  b.prior_t = {1, 2, 3};
  ASSERT_TRUE(db->UpdateImage(b).ok());
  EXPECT_TRUE(db->ReadImage(2)->has_prior_t());
  EXPECT_EQ(*db->NumCameras(), 2u);
  EXPECT_EQ(*db->NumImages(), 2u);
}

TEST(ColmapDatabase, FeaturesAndMatchesRoundTripInEitherPairOrder) {
  ScratchDir dir("db_features");
  auto db = Database::Create(dir / "database.db");
  ASSERT_TRUE(db.ok());
  const uint32_t cam = *db->AddCamera(OpenCvCamera());
  std::vector<uint32_t> ids;
  for (int i = 0; i < 3; ++i) {
    DatabaseImage im;
    im.name = std::to_string(i) + ".png";
    im.camera_id = cam;
    ids.push_back(*db->AddImage(im));
  }
  std::mt19937 rng(5);
  for (uint32_t cols : {2u, 4u, 6u}) {
    KeypointMatrix kp;
    kp.rows = 50;
    kp.cols = cols;
    for (uint32_t k = 0; k < kp.rows * cols; ++k) kp.data.push_back((rng() % 100000) * 0.01f);
    ASSERT_TRUE(db->WriteKeypoints(ids[0], kp).ok());  // Replaces the previous row.
    auto back = db->ReadKeypoints(ids[0]);
    ASSERT_TRUE(back.ok()) << back.status().ToString();
    EXPECT_EQ(back->rows, kp.rows);
    EXPECT_EQ(back->cols, cols);
    EXPECT_EQ(back->data, kp.data);
  }
  KeypointMatrix bad{3, 3, std::vector<float>(9)};
  EXPECT_EQ(db->WriteKeypoints(ids[1], bad).code(), StatusCode::kInvalidArgument);
  KeypointMatrix short_data{3, 2, std::vector<float>(5)};
  EXPECT_EQ(db->WriteKeypoints(ids[1], short_data).code(), StatusCode::kInvalidArgument);
  ASSERT_TRUE(db->WriteKeypoints(ids[1], KeypointMatrix{0, 2, {}}).ok());
  EXPECT_EQ(db->ReadKeypoints(ids[1])->rows, 0u);
  EXPECT_EQ(db->ReadKeypoints(ids[2]).status().code(), StatusCode::kNotFound);

  DescriptorMatrix d;
  d.rows = 50;
  d.cols = 128;
  for (uint32_t k = 0; k < d.rows * d.cols; ++k) d.data.push_back(static_cast<uint8_t>(rng()));
  ASSERT_TRUE(db->WriteDescriptors(ids[0], d).ok());
  auto dback = db->ReadDescriptors(ids[0]);
  ASSERT_TRUE(dback.ok());
  EXPECT_EQ(dback->data, d.data);
  EXPECT_EQ(dback->cols, 128u);
  EXPECT_EQ(*db->NumKeypoints(), 50u);
  EXPECT_EQ(*db->NumDescriptors(), 50u);

  // Matches given as (3 -> 1) are stored for pair (1, 3) with columns swapped, as COLMAP does.
  std::vector<FeatureMatch> m31 = {{0, 10}, {1, 11}, {5, 2}};
  ASSERT_TRUE(db->WriteMatches(ids[2], ids[0], m31).ok());
  EXPECT_EQ(*db->ReadMatches(ids[2], ids[0]), m31);
  const std::vector<FeatureMatch> m13 = {{10, 0}, {11, 1}, {2, 5}};
  EXPECT_EQ(*db->ReadMatches(ids[0], ids[2]), m13);
  ASSERT_TRUE(db->WriteMatches(ids[0], ids[1], {{4, 4}}).ok());
  EXPECT_EQ(db->WriteMatches(ids[1], ids[1], {}).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(db->ReadMatches(ids[1], ids[2]).status().code(), StatusCode::kNotFound);
  auto pairs = db->ReadMatchedPairs();
  ASSERT_TRUE(pairs.ok());
  ASSERT_EQ(pairs->size(), 2u);
  EXPECT_EQ((*pairs)[0].image_id1, ids[0]);
  EXPECT_EQ((*pairs)[0].image_id2, ids[1]);
  EXPECT_EQ((*pairs)[0].num_matches, 1u);
  EXPECT_EQ((*pairs)[1].image_id2, ids[2]);
  EXPECT_EQ((*pairs)[1].num_matches, 3u);
  EXPECT_EQ(*db->NumMatchedPairs(), 2u);
  EXPECT_EQ(*db->NumMatches(), 4u);
  ASSERT_TRUE(db->ClearMatches().ok());
  EXPECT_EQ(*db->NumMatchedPairs(), 0u);
}

TEST(ColmapDatabase, TwoViewGeometryStoresTheInverseForSwappedPairs) {
  ScratchDir dir("db_tvg");
  auto db = Database::Create(dir / "database.db");
  ASSERT_TRUE(db.ok());
  TwoViewGeometry g;
  g.config = TwoViewConfig::kCalibrated;
  g.inlier_matches = {{1, 2}, {3, 4}};
  g.F = {0, -1, 2, 1, 0, -3, -2, 3, 0};
  g.E = {1, 2, 3, 4, 5, 6, 7, 8, 9};
  g.H = {2, 0, 1, 0, 4, 2, 0, 0, 1};
  const double h = std::sqrt(0.5);
  g.qvec = {h, 0, h, 0};
  g.tvec = {1, 2, 3};
  ASSERT_TRUE(db->WriteTwoViewGeometry(5, 9, g).ok());
  auto same = db->ReadTwoViewGeometry(5, 9);
  ASSERT_TRUE(same.ok()) << same.status().ToString();
  EXPECT_EQ(same->config, TwoViewConfig::kCalibrated);
  EXPECT_EQ(same->inlier_matches, g.inlier_matches);
  EXPECT_EQ(same->F, g.F);
  EXPECT_EQ(same->H, g.H);
  EXPECT_EQ(same->tvec, g.tvec);
  // Read in the other order: transposed F/E, inverted H and pose, swapped indices.
  auto inv = db->ReadTwoViewGeometry(9, 5);
  ASSERT_TRUE(inv.ok());
  EXPECT_EQ(inv->inlier_matches, (std::vector<FeatureMatch>{{2, 1}, {4, 3}}));
  EXPECT_EQ(inv->F[1], g.F[3]);
  EXPECT_EQ(inv->E[2], g.E[6]);
  // H * H^-1 = I.
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      double s = 0;
      for (int k = 0; k < 3; ++k) s += g.H[3 * r + k] * inv->H[3 * k + c];
      EXPECT_NEAR(s, r == c ? 1.0 : 0.0, 1e-12);
    }
  }
  // Inverting twice is the identity.
  const TwoViewGeometry twice = g.Inverted().Inverted();
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(twice.tvec[k], g.tvec[k], 1e-12);
  EXPECT_EQ(twice.inlier_matches, g.inlier_matches);
  // Writing from the swapped side stores the same row.
  ASSERT_TRUE(db->WriteTwoViewGeometry(9, 5, *inv).ok());
  auto again = db->ReadTwoViewGeometry(5, 9);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->inlier_matches, g.inlier_matches);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(again->tvec[k], g.tvec[k], 1e-12);
  EXPECT_EQ(*db->NumVerifiedPairs(), 1u);
  EXPECT_EQ(*db->NumInlierMatches(), 2u);
  ASSERT_EQ(db->ReadVerifiedPairs()->size(), 1u);
  ASSERT_TRUE(db->ClearTwoViewGeometries().ok());
  EXPECT_EQ(*db->NumVerifiedPairs(), 0u);
}

TEST(ColmapDatabase, RollbackDiscardsATransaction) {
  ScratchDir dir("db_txn");
  const std::string path = dir / "database.db";
  auto db = Database::Create(path);
  ASSERT_TRUE(db.ok());
  ASSERT_TRUE(db->BeginTransaction().ok());
  ASSERT_TRUE(db->AddCamera(OpenCvCamera()).ok());
  ASSERT_TRUE(db->RollbackTransaction().ok());
  EXPECT_EQ(*db->NumCameras(), 0u);
  ASSERT_TRUE(db->BeginTransaction().ok());
  for (int i = 0; i < 20; ++i) ASSERT_TRUE(db->AddCamera(OpenCvCamera()).ok());
  ASSERT_TRUE(db->CommitTransaction().ok());
  auto reopened = Database::Open(path, /*read_only=*/true);
  ASSERT_TRUE(reopened.ok());
  EXPECT_EQ(*reopened->NumCameras(), 20u);
  EXPECT_FALSE(reopened->AddCamera(OpenCvCamera()).ok());  // Read-only.
}

TEST(ColmapDatabase, OpenRejectsMissingForeignAndIncompleteFiles) {
  ScratchDir dir("db_open");
  auto missing = Database::Open(dir / "nope.db");
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("nope.db"), std::string::npos);

  ASSERT_TRUE(WriteFileAtomically(dir / "garbage.db", std::string(4096, 'g')).ok());
  auto garbage = Database::Open(dir / "garbage.db");
  EXPECT_EQ(garbage.status().code(), StatusCode::kCorruption) << garbage.status().ToString();
  EXPECT_NE(garbage.status().message().find("garbage.db"), std::string::npos);

  RawSql(dir / "partial.db", "CREATE TABLE cameras(camera_id INTEGER, model INTEGER)");
  auto partial = Database::Open(dir / "partial.db");
  EXPECT_EQ(partial.status().code(), StatusCode::kCorruption);
  EXPECT_NE(partial.status().message().find("table cameras has no column width"), std::string::npos)
      << partial.status().message();

  // A real database cut in half: an error, never a crash.
  {
    auto db = Database::Create(dir / "full.db");
    ASSERT_TRUE(db.ok());
    const uint32_t cam = *db->AddCamera(OpenCvCamera());
    ASSERT_TRUE(db->BeginTransaction().ok());
    for (int i = 0; i < 40; ++i) {
      DatabaseImage im;
      im.name = std::to_string(i) + ".png";
      im.camera_id = cam;
      const uint32_t id = *db->AddImage(im);
      ASSERT_TRUE(
          db->WriteKeypoints(id, KeypointMatrix{500, 2, std::vector<float>(1000, 1.f)}).ok());
    }
    ASSERT_TRUE(db->CommitTransaction().ok());
  }
  const std::string bytes = *ReadFileToString(dir / "full.db");
  ASSERT_TRUE(WriteFileAtomically(dir / "half.db", bytes.substr(0, bytes.size() / 2)).ok());
  auto half = Database::Open(dir / "half.db", /*read_only=*/true);
  if (half.ok()) {
    // The schema pages survived; reading the lost rows must fail cleanly.
    bool any_error = false;
    for (uint32_t id = 1; id <= 40; ++id) any_error |= !half->ReadKeypoints(id).ok();
    any_error |= !half->NumKeypoints().ok();
    EXPECT_TRUE(any_error);
  } else {
    EXPECT_NE(half.status().message().find("half.db"), std::string::npos);
  }
}

TEST(ColmapDatabase, CorruptRowsAreReportedWithTable) {
  ScratchDir dir("db_corrupt");
  const std::string path = dir / "database.db";
  {
    auto db = Database::Create(path);
    ASSERT_TRUE(db.ok());
    const uint32_t cam = *db->AddCamera(OpenCvCamera());
    DatabaseImage im;
    im.name = "a.png";
    im.camera_id = cam;
    ASSERT_EQ(*db->AddImage(im), 1u);
    im.name = "b.png";
    ASSERT_EQ(*db->AddImage(im), 2u);
    ASSERT_TRUE(db->WriteKeypoints(1, KeypointMatrix{4, 2, std::vector<float>(8, 1.f)}).ok());
    ASSERT_TRUE(db->WriteDescriptors(1, DescriptorMatrix{4, 128, std::vector<uint8_t>(512)}).ok());
    ASSERT_TRUE(db->WriteMatches(1, 2, {{0, 0}}).ok());
    TwoViewGeometry g;
    g.inlier_matches = {{0, 0}};
    ASSERT_TRUE(db->WriteTwoViewGeometry(1, 2, g).ok());
  }
  struct Case {
    std::string sql;
    std::function<Status(const Database&)> read;
    std::string expect;
  };
  const std::vector<Case> cases = {
      {"UPDATE keypoints SET rows=1000000000",
       [](const Database& d) { return d.ReadKeypoints(1).status(); }, "table keypoints"},
      {"UPDATE keypoints SET rows=-1",
       [](const Database& d) { return d.ReadKeypoints(1).status(); }, "out of range"},
      {"UPDATE keypoints SET cols=3, rows=8, data=zeroblob(96)",
       [](const Database& d) { return d.ReadKeypoints(1).status(); }, "cols must be"},
      {"UPDATE descriptors SET data=zeroblob(7)",
       [](const Database& d) { return d.ReadDescriptors(1).status(); }, "table descriptors"},
      {"UPDATE matches SET cols=3, data=zeroblob(12)",
       [](const Database& d) { return d.ReadMatches(1, 2).status(); }, "2 columns"},
      {"UPDATE two_view_geometries SET F=zeroblob(8)",
       [](const Database& d) { return d.ReadTwoViewGeometry(1, 2).status(); }, "F blob"},
      {"UPDATE two_view_geometries SET config=42",
       [](const Database& d) { return d.ReadTwoViewGeometry(1, 2).status(); }, "unknown config"},
      {"UPDATE cameras SET params=zeroblob(16)",
       [](const Database& d) { return d.ReadCameras().status(); }, "params blob"},
      {"UPDATE cameras SET model=99", [](const Database& d) { return d.ReadCamera(1).status(); },
       "unknown model"},
  };
  const std::string pristine = *ReadFileToString(path);
  for (const Case& c : cases) {
    ASSERT_TRUE(WriteFileAtomically(path, pristine).ok());
    RawSql(path, c.sql);
    auto db = Database::Open(path, /*read_only=*/true);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    const Status s = c.read(*db);
    EXPECT_EQ(s.code(), StatusCode::kCorruption) << c.sql << " -> " << s.ToString();
    EXPECT_NE(s.message().find(c.expect), std::string::npos) << c.sql << " -> " << s.message();
    EXPECT_NE(s.message().find(path), std::string::npos) << s.message();
  }
}

// rows x cols x sizeof(element) wraps in 64 bits for large counts: 2^31 x 2^31 x 4 bytes is 2^64,
// i.e. 0, which an empty blob matched before the product was checked against the blob's size by
// division (the reader then tried to allocate 2^62 floats). Each case must be a Corruption error
// naming the file, the table and the image (or pair).
TEST(ColmapDatabase, HugeRowsAndColsAreCheckedAgainstTheBlobSize) {
  ScratchDir dir("db_huge");
  const std::string path = dir / "database.db";
  {
    auto db = Database::Create(path);
    ASSERT_TRUE(db.ok());
    const uint32_t cam = *db->AddCamera(OpenCvCamera());
    DatabaseImage im;
    im.camera_id = cam;
    for (const char* name : {"a.png", "b.png", "c.png"}) {
      im.name = name;
      ASSERT_TRUE(db->AddImage(im).ok());
    }
    ASSERT_TRUE(db->WriteKeypoints(3, KeypointMatrix{4, 2, std::vector<float>(8, 1.f)}).ok());
    ASSERT_TRUE(db->WriteDescriptors(3, DescriptorMatrix{4, 128, std::vector<uint8_t>(512)}).ok());
    ASSERT_TRUE(db->WriteMatches(2, 3, {{0, 0}}).ok());
    TwoViewGeometry g;
    g.inlier_matches = {{0, 0}};
    ASSERT_TRUE(db->WriteTwoViewGeometry(2, 3, g).ok());
  }
  struct Case {
    std::string sql;
    std::function<Status(const Database&)> read;
    std::string expect;
  };
  const std::string k2_31 = "2147483648", k2_32m1 = "4294967295";
  const std::vector<Case> cases = {
      {"UPDATE keypoints SET rows=" + k2_31 + ", cols=" + k2_31 + ", data=zeroblob(0)",
       [](const Database& d) { return d.ReadKeypoints(3).status(); },
       "table keypoints: image_id 3"},
      {"UPDATE keypoints SET rows=" + k2_32m1 + ", cols=" + k2_32m1 + ", data=zeroblob(32)",
       [](const Database& d) { return d.ReadKeypoints(3).status(); },
       "table keypoints: image_id 3"},
      {"UPDATE keypoints SET rows=1073741824, cols=4, data=zeroblob(0)",  // 2^34 bytes.
       [](const Database& d) { return d.ReadKeypoints(3).status(); }, "more than the blob holds"},
      {"UPDATE descriptors SET rows=" + k2_32m1 + ", cols=" + k2_32m1 + ", data=zeroblob(1)",
       [](const Database& d) { return d.ReadDescriptors(3).status(); },
       "table descriptors: image_id 3"},
      {"UPDATE matches SET rows=" + k2_31 + ", cols=" + k2_31 + ", data=zeroblob(0)",
       [](const Database& d) { return d.ReadMatches(2, 3).status(); },
       "table matches: pair (2, 3)"},
      {"UPDATE two_view_geometries SET rows=" + k2_31 + ", cols=" + k2_31 + ", data=zeroblob(0)",
       [](const Database& d) { return d.ReadTwoViewGeometry(3, 2).status(); },
       "table two_view_geometries: pair (3, 2)"},
  };
  const std::string pristine = *ReadFileToString(path);
  for (const Case& c : cases) {
    ASSERT_TRUE(WriteFileAtomically(path, pristine).ok());
    RawSql(path, c.sql);
    auto db = Database::Open(path, /*read_only=*/true);
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    const Status s = c.read(*db);
    EXPECT_EQ(s.code(), StatusCode::kCorruption) << c.sql << " -> " << s.ToString();
    EXPECT_NE(s.message().find(c.expect), std::string::npos) << c.sql << " -> " << s.message();
    EXPECT_NE(s.message().find(path), std::string::npos) << s.message();
  }
}

}  // namespace
}  // namespace helimap::colmap
