// libFuzzer target over the database.db reader (colmap_io/database.h, docs/fuzzing.md).
//
// SQLite itself is not the subject: the reader's own checks are, i.e. what it does with the values
// a corrupt or hostile database can hold in a well-formed SQLite file. The target therefore keeps
// one valid database (two images, keypoints, descriptors, matches, a two-view geometry, a camera)
// in /dev/shm and, per input, overwrites one row through a raw SQLite connection with values
// decoded from the input, then reads it back through colmap::Database:
//
//   byte 0        table (% 6): keypoints, descriptors, matches, two_view_geometries, cameras,
//                 images
//   bytes 1..8    int64 little-endian: rows (cameras: model id; images: image_id)
//   bytes 9..16   int64 little-endian: cols (cameras: width; images: camera_id)
//   byte 17       two_view_geometries: config; cameras: height
//   byte 18       length of a second blob taken from the end (F, or the images' name)
//   the rest      the data blob (cameras: params)
//
// A crash, a sanitizer report, an allocation beyond the input's size or an accepted row that
// disagrees with its blob (checked below) is a finding.
#include <sqlite3.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "colmap_io/database.h"

namespace {

using namespace helimap::colmap;  // NOLINT

struct Fixture {
  std::string path;
  sqlite3* raw = nullptr;
  Database* db = nullptr;
};

void Die(const char* what) {
  std::fprintf(stderr, "fuzz_colmap_database: %s\n", what);
  std::abort();
}

Fixture& GetFixture() {
  static Fixture* f = [] {
    auto* fx = new Fixture;
    fx->path = "/dev/shm/helimap_fuzz_colmap_db_" + std::to_string(::getpid()) + ".db";
    std::remove(fx->path.c_str());
    {
      auto db = Database::Create(fx->path);
      if (!db.ok()) Die(db.status().ToString().c_str());
      Camera cam{0, CameraModelId::kSimpleRadial, 640, 480, {500.0, 320.0, 240.0, 0.01}};
      if (!db->AddCamera(cam).ok()) Die("AddCamera");
      DatabaseImage im;
      im.camera_id = 1;
      im.name = "a.png";
      if (!db->AddImage(im).ok()) Die("AddImage");
      im.name = "b.png";
      if (!db->AddImage(im).ok()) Die("AddImage");
      if (!db->WriteKeypoints(1, KeypointMatrix{2, 2, {1.f, 2.f, 3.f, 4.f}}).ok()) Die("kp");
      if (!db->WriteDescriptors(1, DescriptorMatrix{1, 4, {1, 2, 3, 4}}).ok()) Die("desc");
      if (!db->WriteMatches(1, 2, {{0, 1}}).ok()) Die("matches");
      TwoViewGeometry g;
      g.inlier_matches = {{0, 1}};
      if (!db->WriteTwoViewGeometry(1, 2, g).ok()) Die("tvg");
    }
    if (sqlite3_open_v2(fx->path.c_str(), &fx->raw, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK) {
      Die("raw open");
    }
    sqlite3_exec(fx->raw, "PRAGMA synchronous=OFF; PRAGMA journal_mode=MEMORY;", nullptr, nullptr,
                 nullptr);
    auto db = Database::Open(fx->path, /*read_only=*/true);
    if (!db.ok()) Die(db.status().ToString().c_str());
    fx->db = new Database(std::move(*db));
    std::atexit([] { std::remove(GetFixture().path.c_str()); });
    return fx;
  }();
  return *f;
}

int64_t ReadInt64(const uint8_t* p) {
  uint64_t v = 0;
  for (int k = 7; k >= 0; --k) v = (v << 8) | p[k];
  return static_cast<int64_t>(v);
}

// Runs `sql` with ?1..?5 bound to (a, b, blob, c, blob2). False when SQLite refused it (e.g. a
// constraint); the input is then skipped, so that no read sees a previous input's row.
bool Update(sqlite3* raw, const char* sql, int64_t a, int64_t b, const std::string& blob, int64_t c,
            const std::string& blob2) {
  sqlite3_stmt* s = nullptr;
  if (sqlite3_prepare_v2(raw, sql, -1, &s, nullptr) != SQLITE_OK) Die(sqlite3_errmsg(raw));
  sqlite3_bind_int64(s, 1, a);
  sqlite3_bind_int64(s, 2, b);
  sqlite3_bind_blob64(s, 3, blob.data(), blob.size(), SQLITE_TRANSIENT);
  sqlite3_bind_int64(s, 4, c);
  sqlite3_bind_blob64(s, 5, blob2.data(), blob2.size(), SQLITE_TRANSIENT);
  const bool done = sqlite3_step(s) == SQLITE_DONE;
  sqlite3_finalize(s);
  return done;
}

// Puts the images table back to the fixture's two rows after an input added or replaced some. The
// other tables need no restoring: an input sets every column of its row that the reads depend
// on. (Restoring every table after every input, a commit each, made the target 5x slower.)
void RestoreImages(sqlite3* raw) {
  const char* sql =
      "BEGIN; DELETE FROM images; "
      "INSERT INTO images(image_id, name, camera_id) VALUES(1, 'a.png', 1), (2, 'b.png', 1); "
      "COMMIT;";
  if (sqlite3_exec(raw, sql, nullptr, nullptr, nullptr) != SQLITE_OK) Die(sqlite3_errmsg(raw));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 19) return 0;
  Fixture& fx = GetFixture();
  const int table = data[0] % 6;
  const int64_t a = ReadInt64(data + 1), b = ReadInt64(data + 9);
  const int64_t c = data[17];
  std::string rest(reinterpret_cast<const char*>(data + 19), size - 19);
  const size_t second = std::min<size_t>(data[18], rest.size());
  const std::string blob2 = rest.substr(rest.size() - second);
  rest.resize(rest.size() - second);
  const Database& db = *fx.db;
  switch (table) {
    case 0: {
      if (!Update(fx.raw, "UPDATE keypoints SET rows=?1, cols=?2, data=?3 WHERE image_id=1", a, b,
                  rest, c, blob2))
        return 0;
      auto kp = db.ReadKeypoints(1);
      if (kp.ok() && kp->data.size() != size_t{kp->rows} * kp->cols) Die("keypoints size");
      if (kp.ok() && kp->data.size() * sizeof(float) != rest.size()) Die("keypoints blob");
      (void)db.NumKeypoints();
      break;
    }
    case 1: {
      if (!Update(fx.raw, "UPDATE descriptors SET rows=?1, cols=?2, data=?3 WHERE image_id=1", a, b,
                  rest, c, blob2))
        return 0;
      auto d = db.ReadDescriptors(1);
      if (d.ok() && d->data.size() != size_t{d->rows} * d->cols) Die("descriptors size");
      (void)db.NumDescriptors();
      break;
    }
    case 2: {
      if (!Update(fx.raw, "UPDATE matches SET rows=?1, cols=?2, data=?3", a, b, rest, c, blob2))
        return 0;
      auto m12 = db.ReadMatches(1, 2);
      auto m21 = db.ReadMatches(2, 1);
      if (m12.ok() != m21.ok() || (m12.ok() && m12->size() != m21->size())) Die("match order");
      if (m12.ok() && m12->size() * 8 != rest.size()) Die("matches blob");
      (void)db.ReadMatchedPairs();
      (void)db.NumMatches();
      break;
    }
    case 3: {
      if (!Update(fx.raw,
                  "UPDATE two_view_geometries SET rows=?1, cols=?2, data=?3, config=?4, F=?5", a, b,
                  rest, c, blob2))
        return 0;
      auto g12 = db.ReadTwoViewGeometry(1, 2);
      auto g21 = db.ReadTwoViewGeometry(2, 1);
      if (g12.ok() != g21.ok()) Die("two-view order");
      (void)db.ReadVerifiedPairs();
      (void)db.NumVerifiedPairs();
      (void)db.NumInlierMatches();
      break;
    }
    case 4: {
      if (!Update(fx.raw, "UPDATE cameras SET model=?1, width=?2, params=?3, height=?4", a, b, rest,
                  c, blob2))
        return 0;
      auto cams = db.ReadCameras();
      if (cams.ok()) {
        for (const auto& [id, cam] : *cams) {
          if (cam.params.size() * sizeof(double) != rest.size()) Die("camera params");
        }
      }
      (void)db.ReadCamera(1);
      (void)db.ReadCameraPriorFocalLength(1);
      break;
    }
    case 5: {
      // A new row (or a changed one) with the input's ids, name and prior blob as text.
      if (!Update(fx.raw,
                  "INSERT OR REPLACE INTO images(image_id, camera_id, name, prior_qw, prior_tx) "
                  "VALUES(?1, ?2, CAST(?5 AS TEXT), ?4, ?3)",
                  a, b, rest, c, blob2))
        return 0;
      (void)db.ReadImages();
      (void)db.ReadImage(static_cast<uint32_t>(a));
      (void)db.ReadImageByName(blob2);
      (void)db.NumImages();
      RestoreImages(fx.raw);
      break;
    }
  }
  return 0;
}
