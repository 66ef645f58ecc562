#include "colmap_io/database.h"

#include <sqlite3.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <functional>
#include <set>
#include <tuple>

#include "base/file_util.h"

namespace helimap::colmap {
namespace {

// The schema exactly as `colmap database_creator` (3.8) writes it (dumped with sqlite3 .schema),
// so that COLMAP's own tools see no difference between its databases and ours.
constexpr const char* kSchema =
    "CREATE TABLE IF NOT EXISTS cameras   (camera_id            INTEGER  PRIMARY KEY "
    "AUTOINCREMENT  NOT NULL,    model                INTEGER                             NOT "
    "NULL,    width                INTEGER                             NOT NULL,    height       "
    "        INTEGER                             NOT NULL,    params               BLOB,    "
    "prior_focal_length   INTEGER                             NOT NULL);"
    "CREATE TABLE IF NOT EXISTS images   (image_id   INTEGER  PRIMARY KEY AUTOINCREMENT  NOT "
    "NULL,    name       TEXT                                NOT NULL UNIQUE,    camera_id  "
    "INTEGER                             NOT NULL,    prior_qw   REAL,    prior_qx   REAL,    "
    "prior_qy   REAL,    prior_qz   REAL,    prior_tx   REAL,    prior_ty   REAL,    prior_tz   "
    "REAL,CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),FOREIGN "
    "KEY(camera_id) REFERENCES cameras(camera_id));"
    "CREATE UNIQUE INDEX IF NOT EXISTS index_name ON images(name);"
    "CREATE TABLE IF NOT EXISTS keypoints   (image_id  INTEGER  PRIMARY KEY  NOT NULL,    rows   "
    "   INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,    data      "
    "BLOB,FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);"
    "CREATE TABLE IF NOT EXISTS descriptors   (image_id  INTEGER  PRIMARY KEY  NOT NULL,    rows "
    "     INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,    data    "
    "  BLOB,FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);"
    "CREATE TABLE IF NOT EXISTS matches   (pair_id  INTEGER  PRIMARY KEY  NOT NULL,    rows     "
    "INTEGER               NOT NULL,    cols     INTEGER               NOT NULL,    data     "
    "BLOB);"
    "CREATE TABLE IF NOT EXISTS two_view_geometries   (pair_id  INTEGER  PRIMARY KEY  NOT NULL,  "
    "  rows     INTEGER               NOT NULL,    cols     INTEGER               NOT NULL,    "
    "data     BLOB,    config   INTEGER               NOT NULL,    F        BLOB,    E        "
    "BLOB,    H        BLOB,    qvec     BLOB,    tvec     BLOB);";

struct TableColumns {
  const char* table;
  std::vector<const char*> columns;
};

const std::vector<TableColumns>& RequiredColumns() {
  static const std::vector<TableColumns> kRequired = {
      {"cameras", {"camera_id", "model", "width", "height", "params", "prior_focal_length"}},
      {"images",
       {"image_id", "name", "camera_id", "prior_qw", "prior_qx", "prior_qy", "prior_qz", "prior_tx",
        "prior_ty", "prior_tz"}},
      {"keypoints", {"image_id", "rows", "cols", "data"}},
      {"descriptors", {"image_id", "rows", "cols", "data"}},
      {"matches", {"pair_id", "rows", "cols", "data"}},
      {"two_view_geometries",
       {"pair_id", "rows", "cols", "data", "config", "F", "E", "H", "qvec", "tvec"}},
  };
  return kRequired;
}

// RAII prepared statement.
class Stmt {
 public:
  Stmt() = default;
  ~Stmt() { sqlite3_finalize(stmt_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;

  int Prepare(sqlite3* db, const char* sql) {
    return sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr);
  }
  sqlite3_stmt* get() const { return stmt_; }

 private:
  sqlite3_stmt* stmt_ = nullptr;
};

void BindDoubleOrNull(sqlite3_stmt* s, int col, double v) {
  if (std::isnan(v)) {
    sqlite3_bind_null(s, col);
  } else {
    sqlite3_bind_double(s, col, v);
  }
}

double ColumnDoubleOrNan(sqlite3_stmt* s, int col) {
  if (sqlite3_column_type(s, col) == SQLITE_NULL) return std::numeric_limits<double>::quiet_NaN();
  return sqlite3_column_double(s, col);
}

void BindBlob(sqlite3_stmt* s, int col, const void* data, size_t bytes) {
  // A zero-length blob (not NULL), as COLMAP writes for empty matrices.
  static const char kEmpty = 0;
  sqlite3_bind_blob64(s, col, bytes == 0 ? &kEmpty : data, bytes, SQLITE_TRANSIENT);
}

Expected<uint32_t> CheckImageId(uint32_t image_id) {
  if (image_id == 0 || image_id >= kMaxNumImages) {
    return Status::InvalidArgument("image_id " + std::to_string(image_id) +
                                   " outside [1, 2147483647)");
  }
  return image_id;
}

// 3x3 inverse by the adjugate; zeros for a singular matrix (as for a model not estimated).
std::array<double, 9> Inverse3x3(const std::array<double, 9>& m) {
  const double c00 = m[4] * m[8] - m[5] * m[7];
  const double c01 = m[5] * m[6] - m[3] * m[8];
  const double c02 = m[3] * m[7] - m[4] * m[6];
  const double det = m[0] * c00 + m[1] * c01 + m[2] * c02;
  if (det == 0.0 || !std::isfinite(det)) return {};
  const double inv = 1.0 / det;
  return {c00 * inv, (m[2] * m[7] - m[1] * m[8]) * inv, (m[1] * m[5] - m[2] * m[4]) * inv,
          c01 * inv, (m[0] * m[8] - m[2] * m[6]) * inv, (m[2] * m[3] - m[0] * m[5]) * inv,
          c02 * inv, (m[1] * m[6] - m[0] * m[7]) * inv, (m[0] * m[4] - m[1] * m[3]) * inv};
}

std::array<double, 9> Transpose3x3(const std::array<double, 9>& m) {
  return {m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]};
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Pair ids and two-view geometry
// ---------------------------------------------------------------------------------------------

uint64_t PairId(uint32_t image_id1, uint32_t image_id2) {
  if (image_id1 > image_id2) std::swap(image_id1, image_id2);
  return kMaxNumImages * image_id1 + image_id2;
}

std::pair<uint32_t, uint32_t> ImageIdsFromPairId(uint64_t pair_id) {
  const uint64_t id2 = pair_id % kMaxNumImages;
  const uint64_t id1 = (pair_id - id2) / kMaxNumImages;
  return {static_cast<uint32_t>(id1), static_cast<uint32_t>(id2)};
}

TwoViewGeometry TwoViewGeometry::Inverted() const {
  TwoViewGeometry inv;
  inv.config = config;
  inv.F = Transpose3x3(F);
  inv.E = Transpose3x3(E);
  inv.H = Inverse3x3(H);
  // cam1_from_cam2 = (cam2_from_cam1)^-1: conjugate rotation, t' = -R^T t.
  inv.qvec = {qvec[0], -qvec[1], -qvec[2], -qvec[3]};
  Image pose;
  pose.qvec = qvec;
  pose.tvec = tvec;
  inv.tvec = ImageCentre(pose);
  inv.inlier_matches.reserve(inlier_matches.size());
  for (const FeatureMatch& m : inlier_matches) {
    inv.inlier_matches.push_back({m.point2d_idx2, m.point2d_idx1});
  }
  return inv;
}

// ---------------------------------------------------------------------------------------------
// Opening and closing
// ---------------------------------------------------------------------------------------------

Database::Database(Database&& other) noexcept
    : path_(std::move(other.path_)), db_(std::exchange(other.db_, nullptr)) {}

Database& Database::operator=(Database&& other) noexcept {
  if (this != &other) {
    Close();
    path_ = std::move(other.path_);
    db_ = std::exchange(other.db_, nullptr);
  }
  return *this;
}

Database::~Database() { Close(); }

void Database::Close() {
  if (db_ != nullptr) sqlite3_close_v2(db_);
  db_ = nullptr;
}

Status Database::SqlError(const char* table, const char* action) const {
  const int code = db_ == nullptr ? SQLITE_ERROR : sqlite3_errcode(db_);
  const std::string msg = path_ + ": table " + table + ": " + action + ": " +
                          (db_ == nullptr ? "database is closed" : sqlite3_errmsg(db_));
  if (code == SQLITE_CORRUPT || code == SQLITE_NOTADB) return Status::Corruption(msg);
  if (code == SQLITE_CONSTRAINT) return Status::InvalidArgument(msg);
  if (code == SQLITE_READONLY) return Status::FailedPrecondition(msg);
  return Status::IoError(msg);
}

Status Database::Exec(const std::string& sql, const char* what) const {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    std::string msg = err != nullptr ? err : "unknown error";
    sqlite3_free(err);
    const int code = sqlite3_errcode(db_);
    const std::string full = path_ + ": " + what + ": " + msg;
    if (code == SQLITE_CORRUPT || code == SQLITE_NOTADB) return Status::Corruption(full);
    return Status::IoError(full);
  }
  return Status::Ok();
}

Expected<Database> Database::Create(const std::string& path) {
  if (PathExists(path)) {
    return Status::FailedPrecondition(path + ": already exists; remove it or use Database::Open");
  }
  Database db;
  db.path_ = path;
  if (sqlite3_open_v2(path.c_str(), &db.db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) !=
      SQLITE_OK) {
    Status s = Status::IoError(
        path + ": cannot create database: " + (db.db_ ? sqlite3_errmsg(db.db_) : "out of memory"));
    db.Close();
    std::remove(path.c_str());
    return s;
  }
  Status s = db.Exec(std::string("BEGIN;") + kSchema + "COMMIT;", "creating the COLMAP schema");
  if (!s.ok()) {
    db.Close();
    std::remove(path.c_str());
    return s;
  }
  HELIMAP_RETURN_IF_ERROR(db.Exec("PRAGMA foreign_keys=ON", "enabling foreign keys"));
  return db;
}

Expected<Database> Database::Open(const std::string& path, bool read_only) {
  if (!PathExists(path)) return Status::NotFound(path + ": no such database file");
  Database db;
  db.path_ = path;
  const int flags = read_only ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE;
  if (sqlite3_open_v2(path.c_str(), &db.db_, flags, nullptr) != SQLITE_OK) {
    Status s = Status::IoError(
        path + ": cannot open database: " + (db.db_ ? sqlite3_errmsg(db.db_) : "out of memory"));
    db.Close();
    return s;
  }
  // Check the schema; the first read also detects a file that is not SQLite at all.
  for (const TableColumns& t : RequiredColumns()) {
    Stmt stmt;
    const std::string sql = std::string("PRAGMA table_info(") + t.table + ")";
    if (stmt.Prepare(db.db_, sql.c_str()) != SQLITE_OK) {
      const int code = sqlite3_errcode(db.db_);
      const std::string msg = path + ": not a COLMAP database (" + sqlite3_errmsg(db.db_) + ")";
      if (code == SQLITE_NOTADB || code == SQLITE_CORRUPT) return Status::Corruption(msg);
      return Status::IoError(msg);
    }
    std::set<std::string> have;
    int rc;
    while ((rc = sqlite3_step(stmt.get())) == SQLITE_ROW) {
      const unsigned char* name = sqlite3_column_text(stmt.get(), 1);
      if (name != nullptr) have.insert(reinterpret_cast<const char*>(name));
    }
    if (rc != SQLITE_DONE) {
      const int code = sqlite3_errcode(db.db_);
      const std::string msg = path + ": not a COLMAP database (" + sqlite3_errmsg(db.db_) + ")";
      if (code == SQLITE_NOTADB || code == SQLITE_CORRUPT) return Status::Corruption(msg);
      return Status::IoError(msg);
    }
    if (have.empty()) {
      return Status::Corruption(path + ": not a COLMAP 3.8 database: table " + t.table +
                                " is missing");
    }
    for (const char* col : t.columns) {
      if (have.count(col) == 0) {
        return Status::Corruption(path + ": not a COLMAP 3.8 database: table " + t.table +
                                  " has no column " + col);
      }
    }
  }
  if (!read_only) {
    HELIMAP_RETURN_IF_ERROR(db.Exec("PRAGMA foreign_keys=ON", "enabling foreign keys"));
  }
  return db;
}

Status Database::BeginTransaction() { return Exec("BEGIN TRANSACTION", "begin transaction"); }
Status Database::CommitTransaction() { return Exec("COMMIT", "commit transaction"); }
Status Database::RollbackTransaction() { return Exec("ROLLBACK", "rollback transaction"); }

// ---------------------------------------------------------------------------------------------
// cameras
// ---------------------------------------------------------------------------------------------

namespace {

Status CheckCamera(const std::string& path, const Camera& camera) {
  if (!IsValidCameraModelId(static_cast<int32_t>(camera.model_id))) {
    return Status::InvalidArgument(path + ": table cameras: unknown camera model id " +
                                   std::to_string(static_cast<int32_t>(camera.model_id)));
  }
  const size_t n = CameraModelNumParams(camera.model_id);
  if (camera.params.size() != n) {
    return Status::InvalidArgument(path + ": table cameras: " + CameraModelName(camera.model_id) +
                                   " needs " + std::to_string(n) + " params, got " +
                                   std::to_string(camera.params.size()));
  }
  if (camera.width > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()) ||
      camera.height > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
    return Status::InvalidArgument(path + ": table cameras: width/height too large");
  }
  return Status::Ok();
}

// Reads one cameras row (camera_id, model, width, height, params, prior_focal_length).
Status CameraFromRow(const std::string& path, sqlite3_stmt* s, Camera* cam) {
  const int64_t id = sqlite3_column_int64(s, 0);
  const int64_t model = sqlite3_column_int64(s, 1);
  const int64_t width = sqlite3_column_int64(s, 2);
  const int64_t height = sqlite3_column_int64(s, 3);
  const std::string where = path + ": table cameras: camera_id " + std::to_string(id);
  if (id <= 0 || id > std::numeric_limits<uint32_t>::max()) {
    return Status::Corruption(where + ": id out of range");
  }
  if (model < 0 || model >= kNumCameraModels) {
    return Status::Corruption(where + ": unknown model id " + std::to_string(model));
  }
  if (width < 0 || height < 0) return Status::Corruption(where + ": negative width/height");
  cam->camera_id = static_cast<uint32_t>(id);
  cam->model_id = static_cast<CameraModelId>(model);
  cam->width = static_cast<uint64_t>(width);
  cam->height = static_cast<uint64_t>(height);
  const size_t n = CameraModelNumParams(cam->model_id);
  const int bytes = sqlite3_column_bytes(s, 4);
  if (static_cast<size_t>(bytes) != n * sizeof(double)) {
    return Status::Corruption(where + ": params blob has " + std::to_string(bytes) +
                              " bytes, model " + CameraModelName(cam->model_id) + " needs " +
                              std::to_string(n * sizeof(double)));
  }
  cam->params.resize(n);
  if (n > 0) std::memcpy(cam->params.data(), sqlite3_column_blob(s, 4), bytes);
  return Status::Ok();
}

}  // namespace

Expected<uint32_t> Database::AddCamera(const Camera& camera, bool prior_focal_length) {
  HELIMAP_RETURN_IF_ERROR(CheckCamera(path_, camera));
  Stmt stmt;
  if (stmt.Prepare(db_,
                   "INSERT INTO cameras(camera_id, model, width, height, params, "
                   "prior_focal_length) VALUES(?, ?, ?, ?, ?, ?)") != SQLITE_OK) {
    return SqlError("cameras", "prepare insert");
  }
  sqlite3_stmt* s = stmt.get();
  if (camera.camera_id == 0) {
    sqlite3_bind_null(s, 1);
  } else {
    sqlite3_bind_int64(s, 1, camera.camera_id);
  }
  sqlite3_bind_int64(s, 2, static_cast<int64_t>(camera.model_id));
  sqlite3_bind_int64(s, 3, static_cast<int64_t>(camera.width));
  sqlite3_bind_int64(s, 4, static_cast<int64_t>(camera.height));
  BindBlob(s, 5, camera.params.data(), camera.params.size() * sizeof(double));
  sqlite3_bind_int64(s, 6, prior_focal_length ? 1 : 0);
  if (sqlite3_step(s) != SQLITE_DONE) return SqlError("cameras", "insert");
  const int64_t id = sqlite3_last_insert_rowid(db_);
  if (id <= 0 || id > std::numeric_limits<uint32_t>::max()) {
    return Status::Internal(path_ + ": table cameras: assigned id out of range");
  }
  return static_cast<uint32_t>(id);
}

Status Database::UpdateCamera(const Camera& camera, bool prior_focal_length) {
  HELIMAP_RETURN_IF_ERROR(CheckCamera(path_, camera));
  Stmt stmt;
  if (stmt.Prepare(db_,
                   "UPDATE cameras SET model=?, width=?, height=?, params=?, "
                   "prior_focal_length=? WHERE camera_id=?") != SQLITE_OK) {
    return SqlError("cameras", "prepare update");
  }
  sqlite3_stmt* s = stmt.get();
  sqlite3_bind_int64(s, 1, static_cast<int64_t>(camera.model_id));
  sqlite3_bind_int64(s, 2, static_cast<int64_t>(camera.width));
  sqlite3_bind_int64(s, 3, static_cast<int64_t>(camera.height));
  BindBlob(s, 4, camera.params.data(), camera.params.size() * sizeof(double));
  sqlite3_bind_int64(s, 5, prior_focal_length ? 1 : 0);
  sqlite3_bind_int64(s, 6, camera.camera_id);
  if (sqlite3_step(s) != SQLITE_DONE) return SqlError("cameras", "update");
  if (sqlite3_changes(db_) == 0) {
    return Status::NotFound(path_ + ": table cameras: no camera_id " +
                            std::to_string(camera.camera_id));
  }
  return Status::Ok();
}

Expected<std::map<uint32_t, Camera>> Database::ReadCameras() const {
  Stmt stmt;
  if (stmt.Prepare(db_,
                   "SELECT camera_id, model, width, height, params, prior_focal_length FROM "
                   "cameras ORDER BY camera_id") != SQLITE_OK) {
    return SqlError("cameras", "prepare select");
  }
  std::map<uint32_t, Camera> cameras;
  int rc;
  while ((rc = sqlite3_step(stmt.get())) == SQLITE_ROW) {
    Camera cam;
    HELIMAP_RETURN_IF_ERROR(CameraFromRow(path_, stmt.get(), &cam));
    cameras.emplace(cam.camera_id, std::move(cam));
  }
  if (rc != SQLITE_DONE) return SqlError("cameras", "select");
  return cameras;
}

Expected<Camera> Database::ReadCamera(uint32_t camera_id) const {
  Stmt stmt;
  if (stmt.Prepare(db_,
                   "SELECT camera_id, model, width, height, params, prior_focal_length FROM "
                   "cameras WHERE camera_id=?") != SQLITE_OK) {
    return SqlError("cameras", "prepare select");
  }
  sqlite3_bind_int64(stmt.get(), 1, camera_id);
  const int rc = sqlite3_step(stmt.get());
  if (rc == SQLITE_DONE) {
    return Status::NotFound(path_ + ": table cameras: no camera_id " + std::to_string(camera_id));
  }
  if (rc != SQLITE_ROW) return SqlError("cameras", "select");
  Camera cam;
  HELIMAP_RETURN_IF_ERROR(CameraFromRow(path_, stmt.get(), &cam));
  return cam;
}

Expected<bool> Database::ReadCameraPriorFocalLength(uint32_t camera_id) const {
  Stmt stmt;
  if (stmt.Prepare(db_, "SELECT prior_focal_length FROM cameras WHERE camera_id=?") != SQLITE_OK) {
    return SqlError("cameras", "prepare select");
  }
  sqlite3_bind_int64(stmt.get(), 1, camera_id);
  const int rc = sqlite3_step(stmt.get());
  if (rc == SQLITE_DONE) {
    return Status::NotFound(path_ + ": table cameras: no camera_id " + std::to_string(camera_id));
  }
  if (rc != SQLITE_ROW) return SqlError("cameras", "select");
  return sqlite3_column_int64(stmt.get(), 0) != 0;
}

// ---------------------------------------------------------------------------------------------
// images
// ---------------------------------------------------------------------------------------------

namespace {

constexpr const char* kSelectImage =
    "SELECT image_id, name, camera_id, prior_qw, prior_qx, prior_qy, prior_qz, prior_tx, "
    "prior_ty, prior_tz FROM images";

Status ImageFromRow(const std::string& path, sqlite3_stmt* s, DatabaseImage* img) {
  const int64_t id = sqlite3_column_int64(s, 0);
  const int64_t cam = sqlite3_column_int64(s, 2);
  if (id <= 0 || static_cast<uint64_t>(id) >= kMaxNumImages || cam < 0 ||
      cam > std::numeric_limits<uint32_t>::max()) {
    return Status::Corruption(path + ": table images: image_id " + std::to_string(id) +
                              " or its camera_id " + std::to_string(cam) + " out of range");
  }
  img->image_id = static_cast<uint32_t>(id);
  const unsigned char* name = sqlite3_column_text(s, 1);
  img->name = name == nullptr
                  ? std::string()
                  : std::string(reinterpret_cast<const char*>(name), sqlite3_column_bytes(s, 1));
  img->camera_id = static_cast<uint32_t>(cam);
  for (int k = 0; k < 4; ++k) img->prior_q[k] = ColumnDoubleOrNan(s, 3 + k);
  for (int k = 0; k < 3; ++k) img->prior_t[k] = ColumnDoubleOrNan(s, 7 + k);
  return Status::Ok();
}

void BindImagePriors(sqlite3_stmt* s, int first_col, const DatabaseImage& image) {
  for (int k = 0; k < 4; ++k) BindDoubleOrNull(s, first_col + k, image.prior_q[k]);
  for (int k = 0; k < 3; ++k) BindDoubleOrNull(s, first_col + 4 + k, image.prior_t[k]);
}

}  // namespace

Expected<uint32_t> Database::AddImage(const DatabaseImage& image) {
  if (image.name.empty()) {
    return Status::InvalidArgument(path_ + ": table images: empty image name");
  }
  if (image.image_id != 0) HELIMAP_RETURN_IF_ERROR(CheckImageId(image.image_id).status());
  Stmt stmt;
  if (stmt.Prepare(
          db_,
          "INSERT INTO images(image_id, name, camera_id, prior_qw, prior_qx, prior_qy, "
          "prior_qz, prior_tx, prior_ty, prior_tz) VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?)") !=
      SQLITE_OK) {
    return SqlError("images", "prepare insert");
  }
  sqlite3_stmt* s = stmt.get();
  if (image.image_id == 0) {
    sqlite3_bind_null(s, 1);
  } else {
    sqlite3_bind_int64(s, 1, image.image_id);
  }
  sqlite3_bind_text(s, 2, image.name.c_str(), static_cast<int>(image.name.size()),
                    SQLITE_TRANSIENT);
  sqlite3_bind_int64(s, 3, image.camera_id);
  BindImagePriors(s, 4, image);
  if (sqlite3_step(s) != SQLITE_DONE) {
    return SqlError("images", ("insert '" + image.name + "'").c_str());
  }
  const int64_t id = sqlite3_last_insert_rowid(db_);
  if (id <= 0 || static_cast<uint64_t>(id) >= kMaxNumImages) {
    return Status::Internal(path_ + ": table images: assigned id out of range");
  }
  return static_cast<uint32_t>(id);
}

Status Database::UpdateImage(const DatabaseImage& image) {
  Stmt stmt;
  if (stmt.Prepare(db_,
                   "UPDATE images SET name=?, camera_id=?, prior_qw=?, prior_qx=?, prior_qy=?, "
                   "prior_qz=?, prior_tx=?, prior_ty=?, prior_tz=? WHERE image_id=?") !=
      SQLITE_OK) {
    return SqlError("images", "prepare update");
  }
  sqlite3_stmt* s = stmt.get();
  sqlite3_bind_text(s, 1, image.name.c_str(), static_cast<int>(image.name.size()),
                    SQLITE_TRANSIENT);
  sqlite3_bind_int64(s, 2, image.camera_id);
  BindImagePriors(s, 3, image);
  sqlite3_bind_int64(s, 10, image.image_id);
  if (sqlite3_step(s) != SQLITE_DONE) return SqlError("images", "update");
  if (sqlite3_changes(db_) == 0) {
    return Status::NotFound(path_ + ": table images: no image_id " +
                            std::to_string(image.image_id));
  }
  return Status::Ok();
}

Expected<std::vector<DatabaseImage>> Database::ReadImages() const {
  Stmt stmt;
  const std::string sql = std::string(kSelectImage) + " ORDER BY image_id";
  if (stmt.Prepare(db_, sql.c_str()) != SQLITE_OK) return SqlError("images", "prepare select");
  std::vector<DatabaseImage> images;
  int rc;
  while ((rc = sqlite3_step(stmt.get())) == SQLITE_ROW) {
    DatabaseImage img;
    HELIMAP_RETURN_IF_ERROR(ImageFromRow(path_, stmt.get(), &img));
    images.push_back(std::move(img));
  }
  if (rc != SQLITE_DONE) return SqlError("images", "select");
  return images;
}

Expected<DatabaseImage> Database::ReadImage(uint32_t image_id) const {
  Stmt stmt;
  const std::string sql = std::string(kSelectImage) + " WHERE image_id=?";
  if (stmt.Prepare(db_, sql.c_str()) != SQLITE_OK) return SqlError("images", "prepare select");
  sqlite3_bind_int64(stmt.get(), 1, image_id);
  const int rc = sqlite3_step(stmt.get());
  if (rc == SQLITE_DONE) {
    return Status::NotFound(path_ + ": table images: no image_id " + std::to_string(image_id));
  }
  if (rc != SQLITE_ROW) return SqlError("images", "select");
  DatabaseImage img;
  HELIMAP_RETURN_IF_ERROR(ImageFromRow(path_, stmt.get(), &img));
  return img;
}

Expected<DatabaseImage> Database::ReadImageByName(const std::string& name) const {
  Stmt stmt;
  const std::string sql = std::string(kSelectImage) + " WHERE name=?";
  if (stmt.Prepare(db_, sql.c_str()) != SQLITE_OK) return SqlError("images", "prepare select");
  sqlite3_bind_text(stmt.get(), 1, name.c_str(), static_cast<int>(name.size()), SQLITE_TRANSIENT);
  const int rc = sqlite3_step(stmt.get());
  if (rc == SQLITE_DONE) {
    return Status::NotFound(path_ + ": table images: no image named '" + name + "'");
  }
  if (rc != SQLITE_ROW) return SqlError("images", "select");
  DatabaseImage img;
  HELIMAP_RETURN_IF_ERROR(ImageFromRow(path_, stmt.get(), &img));
  return img;
}

// ---------------------------------------------------------------------------------------------
// Matrix blobs (keypoints, descriptors, matches, two-view geometries)
// ---------------------------------------------------------------------------------------------

namespace {

// Writes (id, rows, cols, data) into `table` with INSERT OR REPLACE.
Status WriteMatrixRow(sqlite3* db, const std::string& path, const char* table, const char* key,
                      int64_t id, uint32_t rows, uint32_t cols, const void* data, size_t bytes,
                      const std::function<Status(const char*, const char*)>& sql_error) {
  Stmt stmt;
  const std::string sql = std::string("INSERT OR REPLACE INTO ") + table + "(" + key +
                          ", rows, cols, data) VALUES(?, ?, ?, ?)";
  if (stmt.Prepare(db, sql.c_str()) != SQLITE_OK) return sql_error(table, "prepare insert");
  sqlite3_bind_int64(stmt.get(), 1, id);
  sqlite3_bind_int64(stmt.get(), 2, rows);
  sqlite3_bind_int64(stmt.get(), 3, cols);
  BindBlob(stmt.get(), 4, data, bytes);
  if (sqlite3_step(stmt.get()) != SQLITE_DONE) return sql_error(table, "insert");
  return Status::Ok();
}

// Validates (rows, cols, blob) of column `first_col`.. of the current row and copies the blob
// into `out` (resized to rows * cols elements of T). Allocation is bounded by the blob's real
// size, never by the stored counts.
template <typename T>
Status ReadMatrixColumns(sqlite3_stmt* s, int first_col, const std::string& where, uint32_t* rows,
                         uint32_t* cols, std::vector<T>* out) {
  const int64_t r = sqlite3_column_int64(s, first_col);
  const int64_t c = sqlite3_column_int64(s, first_col + 1);
  if (r < 0 || c < 0 || r > std::numeric_limits<uint32_t>::max() ||
      c > std::numeric_limits<uint32_t>::max()) {
    return Status::Corruption(where + ": rows " + std::to_string(r) + " / cols " +
                              std::to_string(c) + " out of range");
  }
  const int bytes = sqlite3_column_bytes(s, first_col + 2);
  const void* blob = sqlite3_column_blob(s, first_col + 2);
  // rows x cols x sizeof(T) in uint64 wraps for large counts (2^31 x 2^31 x 4 = 2^64 is 0, which
  // a zero-length blob would "match"), so the product is checked against the blob's real size by
  // division before it is formed.
  const uint64_t blob_bytes = bytes < 0 ? 0 : static_cast<uint64_t>(bytes);
  const uint64_t ur = static_cast<uint64_t>(r), uc = static_cast<uint64_t>(c);
  const bool fits = ur == 0 || uc == 0 || (uc <= blob_bytes / sizeof(T) / ur);
  if (bytes < 0 || !fits || ur * uc * sizeof(T) != blob_bytes) {
    const std::string needs =
        fits ? std::to_string(ur * uc * sizeof(T)) : "more than the blob holds";
    return Status::Corruption(where + ": data blob has " + std::to_string(bytes) +
                              " bytes, rows x cols = " + std::to_string(r) + " x " +
                              std::to_string(c) + " of " + std::to_string(sizeof(T)) +
                              " bytes needs " + needs);
  }
  *rows = static_cast<uint32_t>(r);
  *cols = static_cast<uint32_t>(c);
  out->resize(static_cast<size_t>(r) * static_cast<size_t>(c));
  if (bytes > 0) std::memcpy(out->data(), blob, bytes);
  return Status::Ok();
}

std::vector<uint32_t> FlattenMatches(const std::vector<FeatureMatch>& matches, bool swap) {
  std::vector<uint32_t> flat;
  flat.reserve(matches.size() * 2);
  for (const FeatureMatch& m : matches) {
    flat.push_back(swap ? m.point2d_idx2 : m.point2d_idx1);
    flat.push_back(swap ? m.point2d_idx1 : m.point2d_idx2);
  }
  return flat;
}

Status UnflattenMatches(const std::vector<uint32_t>& flat, uint32_t rows, uint32_t cols, bool swap,
                        const std::string& where, std::vector<FeatureMatch>* out) {
  if (rows > 0 && cols != 2) {
    return Status::Corruption(where + ": matches need 2 columns, found " + std::to_string(cols));
  }
  out->resize(rows);
  for (uint32_t i = 0; i < rows; ++i) {
    const uint32_t a = flat[2 * size_t{i}], b = flat[2 * size_t{i} + 1];
    (*out)[i] = swap ? FeatureMatch{b, a} : FeatureMatch{a, b};
  }
  return Status::Ok();
}

Status ReadFixedDoubles(sqlite3_stmt* s, int col, const std::string& where, const char* name,
                        double* out, size_t n) {
  const int bytes = sqlite3_column_bytes(s, col);
  if (bytes == 0) return Status::Ok();  // Not estimated; the caller's default stays.
  if (static_cast<size_t>(bytes) != n * sizeof(double)) {
    return Status::Corruption(where + ": " + name + " blob has " + std::to_string(bytes) +
                              " bytes, expected " + std::to_string(n * sizeof(double)));
  }
  std::memcpy(out, sqlite3_column_blob(s, col), bytes);
  return Status::Ok();
}

}  // namespace

Status Database::WriteKeypoints(uint32_t image_id, const KeypointMatrix& keypoints) {
  if (keypoints.cols != 2 && keypoints.cols != 4 && keypoints.cols != 6) {
    return Status::InvalidArgument(path_ + ": table keypoints: cols must be 2, 4 or 6, got " +
                                   std::to_string(keypoints.cols));
  }
  if (keypoints.data.size() != size_t{keypoints.rows} * keypoints.cols) {
    return Status::InvalidArgument(
        path_ + ": table keypoints: data has " + std::to_string(keypoints.data.size()) +
        " values, rows x cols = " + std::to_string(size_t{keypoints.rows} * keypoints.cols));
  }
  return WriteMatrixRow(db_, path_, "keypoints", "image_id", image_id, keypoints.rows,
                        keypoints.cols, keypoints.data.data(),
                        keypoints.data.size() * sizeof(float),
                        [this](const char* t, const char* a) { return SqlError(t, a); });
}

Expected<KeypointMatrix> Database::ReadKeypoints(uint32_t image_id) const {
  Stmt stmt;
  if (stmt.Prepare(db_, "SELECT rows, cols, data FROM keypoints WHERE image_id=?") != SQLITE_OK) {
    return SqlError("keypoints", "prepare select");
  }
  sqlite3_bind_int64(stmt.get(), 1, image_id);
  const int rc = sqlite3_step(stmt.get());
  const std::string where = path_ + ": table keypoints: image_id " + std::to_string(image_id);
  if (rc == SQLITE_DONE) return Status::NotFound(where + ": no keypoints");
  if (rc != SQLITE_ROW) return SqlError("keypoints", "select");
  KeypointMatrix kp;
  HELIMAP_RETURN_IF_ERROR(ReadMatrixColumns(stmt.get(), 0, where, &kp.rows, &kp.cols, &kp.data));
  if (kp.rows > 0 && kp.cols != 2 && kp.cols != 4 && kp.cols != 6) {
    return Status::Corruption(where + ": cols must be 2, 4 or 6, found " + std::to_string(kp.cols));
  }
  return kp;
}

Status Database::WriteDescriptors(uint32_t image_id, const DescriptorMatrix& descriptors) {
  if (descriptors.data.size() != size_t{descriptors.rows} * descriptors.cols) {
    return Status::InvalidArgument(
        path_ + ": table descriptors: data has " + std::to_string(descriptors.data.size()) +
        " values, rows x cols = " + std::to_string(size_t{descriptors.rows} * descriptors.cols));
  }
  return WriteMatrixRow(db_, path_, "descriptors", "image_id", image_id, descriptors.rows,
                        descriptors.cols, descriptors.data.data(), descriptors.data.size(),
                        [this](const char* t, const char* a) { return SqlError(t, a); });
}

Expected<DescriptorMatrix> Database::ReadDescriptors(uint32_t image_id) const {
  Stmt stmt;
  if (stmt.Prepare(db_, "SELECT rows, cols, data FROM descriptors WHERE image_id=?") != SQLITE_OK) {
    return SqlError("descriptors", "prepare select");
  }
  sqlite3_bind_int64(stmt.get(), 1, image_id);
  const int rc = sqlite3_step(stmt.get());
  const std::string where = path_ + ": table descriptors: image_id " + std::to_string(image_id);
  if (rc == SQLITE_DONE) return Status::NotFound(where + ": no descriptors");
  if (rc != SQLITE_ROW) return SqlError("descriptors", "select");
  DescriptorMatrix d;
  HELIMAP_RETURN_IF_ERROR(ReadMatrixColumns(stmt.get(), 0, where, &d.rows, &d.cols, &d.data));
  return d;
}

Status Database::WriteMatches(uint32_t image_id1, uint32_t image_id2,
                              const std::vector<FeatureMatch>& matches) {
  if (image_id1 == image_id2) {
    return Status::InvalidArgument(path_ + ": table matches: pair of image " +
                                   std::to_string(image_id1) + " with itself");
  }
  if (matches.size() > std::numeric_limits<uint32_t>::max()) {
    return Status::InvalidArgument(path_ + ": table matches: too many matches");
  }
  const std::vector<uint32_t> flat =
      FlattenMatches(matches, ShouldSwapImagePair(image_id1, image_id2));
  return WriteMatrixRow(
      db_, path_, "matches", "pair_id", static_cast<int64_t>(PairId(image_id1, image_id2)),
      static_cast<uint32_t>(matches.size()), 2, flat.data(), flat.size() * sizeof(uint32_t),
      [this](const char* t, const char* a) { return SqlError(t, a); });
}

Expected<std::vector<FeatureMatch>> Database::ReadMatches(uint32_t image_id1,
                                                          uint32_t image_id2) const {
  Stmt stmt;
  if (stmt.Prepare(db_, "SELECT rows, cols, data FROM matches WHERE pair_id=?") != SQLITE_OK) {
    return SqlError("matches", "prepare select");
  }
  sqlite3_bind_int64(stmt.get(), 1, static_cast<int64_t>(PairId(image_id1, image_id2)));
  const int rc = sqlite3_step(stmt.get());
  const std::string where = path_ + ": table matches: pair (" + std::to_string(image_id1) + ", " +
                            std::to_string(image_id2) + ")";
  if (rc == SQLITE_DONE) return Status::NotFound(where + ": no matches");
  if (rc != SQLITE_ROW) return SqlError("matches", "select");
  uint32_t rows = 0, cols = 0;
  std::vector<uint32_t> flat;
  HELIMAP_RETURN_IF_ERROR(ReadMatrixColumns(stmt.get(), 0, where, &rows, &cols, &flat));
  std::vector<FeatureMatch> matches;
  HELIMAP_RETURN_IF_ERROR(UnflattenMatches(
      flat, rows, cols, ShouldSwapImagePair(image_id1, image_id2), where, &matches));
  return matches;
}

Status Database::WriteTwoViewGeometry(uint32_t image_id1, uint32_t image_id2,
                                      const TwoViewGeometry& geometry) {
  if (image_id1 == image_id2) {
    return Status::InvalidArgument(path_ + ": table two_view_geometries: pair of image " +
                                   std::to_string(image_id1) + " with itself");
  }
  const bool swap = ShouldSwapImagePair(image_id1, image_id2);
  const TwoViewGeometry g = swap ? geometry.Inverted() : geometry;
  const std::vector<uint32_t> flat = FlattenMatches(g.inlier_matches, false);
  Stmt stmt;
  if (stmt.Prepare(db_,
                   "INSERT OR REPLACE INTO two_view_geometries(pair_id, rows, cols, data, config, "
                   "F, E, H, qvec, tvec) VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?)") != SQLITE_OK) {
    return SqlError("two_view_geometries", "prepare insert");
  }
  sqlite3_stmt* s = stmt.get();
  sqlite3_bind_int64(s, 1, static_cast<int64_t>(PairId(image_id1, image_id2)));
  sqlite3_bind_int64(s, 2, static_cast<int64_t>(g.inlier_matches.size()));
  sqlite3_bind_int64(s, 3, 2);
  BindBlob(s, 4, flat.data(), flat.size() * sizeof(uint32_t));
  sqlite3_bind_int64(s, 5, static_cast<int>(g.config));
  BindBlob(s, 6, g.F.data(), sizeof(g.F));
  BindBlob(s, 7, g.E.data(), sizeof(g.E));
  BindBlob(s, 8, g.H.data(), sizeof(g.H));
  BindBlob(s, 9, g.qvec.data(), sizeof(g.qvec));
  BindBlob(s, 10, g.tvec.data(), sizeof(g.tvec));
  if (sqlite3_step(s) != SQLITE_DONE) return SqlError("two_view_geometries", "insert");
  return Status::Ok();
}

Expected<TwoViewGeometry> Database::ReadTwoViewGeometry(uint32_t image_id1,
                                                        uint32_t image_id2) const {
  Stmt stmt;
  if (stmt.Prepare(db_,
                   "SELECT rows, cols, data, config, F, E, H, qvec, tvec FROM "
                   "two_view_geometries WHERE pair_id=?") != SQLITE_OK) {
    return SqlError("two_view_geometries", "prepare select");
  }
  sqlite3_stmt* s = stmt.get();
  sqlite3_bind_int64(s, 1, static_cast<int64_t>(PairId(image_id1, image_id2)));
  const int rc = sqlite3_step(s);
  const std::string where = path_ + ": table two_view_geometries: pair (" +
                            std::to_string(image_id1) + ", " + std::to_string(image_id2) + ")";
  if (rc == SQLITE_DONE) return Status::NotFound(where + ": no two-view geometry");
  if (rc != SQLITE_ROW) return SqlError("two_view_geometries", "select");
  uint32_t rows = 0, cols = 0;
  std::vector<uint32_t> flat;
  HELIMAP_RETURN_IF_ERROR(ReadMatrixColumns(s, 0, where, &rows, &cols, &flat));
  TwoViewGeometry g;
  HELIMAP_RETURN_IF_ERROR(UnflattenMatches(flat, rows, cols, false, where, &g.inlier_matches));
  const int64_t config = sqlite3_column_int64(s, 3);
  if (config < 0 || config > static_cast<int>(TwoViewConfig::kMultiple)) {
    return Status::Corruption(where + ": unknown config " + std::to_string(config));
  }
  g.config = static_cast<TwoViewConfig>(config);
  HELIMAP_RETURN_IF_ERROR(ReadFixedDoubles(s, 4, where, "F", g.F.data(), 9));
  HELIMAP_RETURN_IF_ERROR(ReadFixedDoubles(s, 5, where, "E", g.E.data(), 9));
  HELIMAP_RETURN_IF_ERROR(ReadFixedDoubles(s, 6, where, "H", g.H.data(), 9));
  HELIMAP_RETURN_IF_ERROR(ReadFixedDoubles(s, 7, where, "qvec", g.qvec.data(), 4));
  HELIMAP_RETURN_IF_ERROR(ReadFixedDoubles(s, 8, where, "tvec", g.tvec.data(), 3));
  if (ShouldSwapImagePair(image_id1, image_id2)) return g.Inverted();
  return g;
}

namespace {

Expected<std::vector<ImagePairCount>> ReadPairs(sqlite3* db, const char* sql,
                                                const std::function<Status()>& sql_error) {
  Stmt stmt;
  if (stmt.Prepare(db, sql) != SQLITE_OK) return sql_error();
  std::vector<ImagePairCount> pairs;
  int rc;
  while ((rc = sqlite3_step(stmt.get())) == SQLITE_ROW) {
    const int64_t pair_id = sqlite3_column_int64(stmt.get(), 0);
    const int64_t rows = sqlite3_column_int64(stmt.get(), 1);
    ImagePairCount p;
    std::tie(p.image_id1, p.image_id2) = ImageIdsFromPairId(static_cast<uint64_t>(pair_id));
    p.num_matches =
        static_cast<uint32_t>(std::clamp<int64_t>(rows, 0, std::numeric_limits<uint32_t>::max()));
    pairs.push_back(p);
  }
  if (rc != SQLITE_DONE) return sql_error();
  return pairs;
}

}  // namespace

Expected<std::vector<ImagePairCount>> Database::ReadMatchedPairs() const {
  return ReadPairs(db_, "SELECT pair_id, rows FROM matches ORDER BY pair_id",
                   [this] { return SqlError("matches", "select pairs"); });
}

Expected<std::vector<ImagePairCount>> Database::ReadVerifiedPairs() const {
  return ReadPairs(db_, "SELECT pair_id, rows FROM two_view_geometries ORDER BY pair_id",
                   [this] { return SqlError("two_view_geometries", "select pairs"); });
}

Status Database::ClearMatches() { return Exec("DELETE FROM matches", "clearing table matches"); }

Status Database::ClearTwoViewGeometries() {
  return Exec("DELETE FROM two_view_geometries", "clearing table two_view_geometries");
}

// ---------------------------------------------------------------------------------------------
// Counts
// ---------------------------------------------------------------------------------------------

Expected<uint64_t> Database::QueryCount(const std::string& sql, const char* table) const {
  Stmt stmt;
  if (stmt.Prepare(db_, sql.c_str()) != SQLITE_OK) return SqlError(table, "prepare count");
  if (sqlite3_step(stmt.get()) != SQLITE_ROW) return SqlError(table, "count");
  const int64_t n = sqlite3_column_int64(stmt.get(), 0);  // NULL (empty SUM) reads as 0.
  if (n < 0) return Status::Corruption(path_ + ": table " + table + ": negative row counts");
  return static_cast<uint64_t>(n);
}

Expected<uint64_t> Database::NumCameras() const {
  return QueryCount("SELECT COUNT(*) FROM cameras", "cameras");
}
Expected<uint64_t> Database::NumImages() const {
  return QueryCount("SELECT COUNT(*) FROM images", "images");
}
Expected<uint64_t> Database::NumKeypoints() const {
  return QueryCount("SELECT SUM(rows) FROM keypoints", "keypoints");
}
Expected<uint64_t> Database::NumDescriptors() const {
  return QueryCount("SELECT SUM(rows) FROM descriptors", "descriptors");
}
Expected<uint64_t> Database::NumMatchedPairs() const {
  return QueryCount("SELECT COUNT(*) FROM matches", "matches");
}
Expected<uint64_t> Database::NumMatches() const {
  return QueryCount("SELECT SUM(rows) FROM matches", "matches");
}
Expected<uint64_t> Database::NumVerifiedPairs() const {
  return QueryCount("SELECT COUNT(*) FROM two_view_geometries WHERE rows > 0",
                    "two_view_geometries");
}
Expected<uint64_t> Database::NumInlierMatches() const {
  return QueryCount("SELECT SUM(rows) FROM two_view_geometries", "two_view_geometries");
}

}  // namespace helimap::colmap
