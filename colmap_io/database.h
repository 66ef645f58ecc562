// COLMAP 3.8's database.db: the SQLite file through which features and matches reach `colmap
// mapper`.
//
// The map builder extracts its own features (features/), so it does not run COLMAP's extractor and
// matcher; it writes cameras, images, keypoints (and descriptors) and matches or verified
// two-view geometries into a database with exactly the schema `colmap database_creator` makes, and
// then runs `colmap matches_importer` / `colmap mapper` on it. The schema, blob layouts, pair_id
// and the two-view configuration codes are documented in docs/colmap_io.md.
//
// Blob layouts (all little-endian, row-major):
//   cameras.params               float64 x CameraModelNumParams(model)
//   keypoints.data               float32 rows x cols, cols in {2 (x,y), 4 (x,y,scale,orientation),
//                                6 (x,y,a11,a12,a21,a22)}; pixels in COLMAP's convention
//                                (centre of the top-left pixel at (0.5, 0.5)).
//   descriptors.data             uint8 rows x cols (128 for SIFT; the mapper does not read them).
//   matches.data, two_view_geometries.data
//                                uint32 rows x 2: (index into image_id1's keypoints, index into
//                                image_id2's keypoints) for the ordered pair id1 < id2.
//   two_view_geometries.F/E/H    float64 3x3 row-major; qvec float64 x4, tvec float64 x3.
// A reader checks every blob's byte count against rows x cols before it copies; a mismatch is a
// Corruption error naming the file, the table and the row.
//
// Thread-safety: a Database object is not thread-safe (one SQLite connection); use one per thread.
// This library needs SQLite and is not built with HELIMAP_ROVER_ONLY.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "base/status.h"
#include "colmap_io/model.h"

struct sqlite3;
struct sqlite3_stmt;

namespace helimap::colmap {

// Image ids in the database are in [1, kMaxNumImages); pair ids combine two of them.
inline constexpr uint64_t kMaxNumImages = 2147483647;

// COLMAP's id of an unordered image pair: kMaxNumImages * min(id1, id2) + max(id1, id2).
uint64_t PairId(uint32_t image_id1, uint32_t image_id2);

// Inverse of PairId(): returns (smaller id, larger id).
std::pair<uint32_t, uint32_t> ImageIdsFromPairId(uint64_t pair_id);

// True when matches for (image_id1, image_id2) are stored swapped, i.e. image_id1 > image_id2.
inline bool ShouldSwapImagePair(uint32_t image_id1, uint32_t image_id2) {
  return image_id1 > image_id2;
}

// two_view_geometries.config, COLMAP's TwoViewGeometry::ConfigurationType.
enum class TwoViewConfig : int {
  kUndefined = 0,
  kDegenerate = 1,
  kCalibrated = 2,
  kUncalibrated = 3,
  kPlanar = 4,
  kPanoramic = 5,
  kPlanarOrPanoramic = 6,
  kWatermark = 7,
  kMultiple = 8,
};

// A row of the images table. Priors are NaN when absent (stored as NULL). When the extractor read
// EXIF GPS, COLMAP 3.8 stores (lat_deg, lon_deg, alt_m) in prior_t; spatial_matcher uses prior_t.
struct DatabaseImage {
  uint32_t image_id = 0;  // 0 in AddImage() means "assign the next id".
  std::string name;       // Relative to the image folder; unique.
  uint32_t camera_id = 0;
  std::array<double, 4> prior_q = {std::numeric_limits<double>::quiet_NaN(),
                                   std::numeric_limits<double>::quiet_NaN(),
                                   std::numeric_limits<double>::quiet_NaN(),
                                   std::numeric_limits<double>::quiet_NaN()};  // qw qx qy qz.
  std::array<double, 3> prior_t = {std::numeric_limits<double>::quiet_NaN(),
                                   std::numeric_limits<double>::quiet_NaN(),
                                   std::numeric_limits<double>::quiet_NaN()};

  bool has_prior_t() const {
    return !std::isnan(prior_t[0]) && !std::isnan(prior_t[1]) && !std::isnan(prior_t[2]);
  }
};

// Keypoints of one image: rows x cols float32, row-major (see the header comment for cols).
struct KeypointMatrix {
  uint32_t rows = 0;
  uint32_t cols = 0;
  std::vector<float> data;  // rows * cols values.

  float at(uint32_t row, uint32_t col) const { return data[size_t{row} * cols + col]; }
};

// Descriptors of one image: rows x cols uint8, row-major.
struct DescriptorMatrix {
  uint32_t rows = 0;
  uint32_t cols = 0;
  std::vector<uint8_t> data;  // rows * cols values.
};

// A correspondence between keypoint point2d_idx1 of the first image and point2d_idx2 of the
// second.
struct FeatureMatch {
  uint32_t point2d_idx1 = 0;
  uint32_t point2d_idx2 = 0;

  bool operator==(const FeatureMatch& o) const {
    return point2d_idx1 == o.point2d_idx1 && point2d_idx2 == o.point2d_idx2;
  }
};

// A verified two-view relation: configuration, inlier matches and the models COLMAP estimated.
// Matrices are row-major; F and E map image-1 points to epipolar lines in image 2 (x2^T F x1 = 0),
// H maps image 1 to image 2; (qvec, tvec) is cam2_from_cam1. Models not estimated are zeros.
struct TwoViewGeometry {
  TwoViewConfig config = TwoViewConfig::kUndefined;
  std::vector<FeatureMatch> inlier_matches;
  std::array<double, 9> F = {};
  std::array<double, 9> E = {};
  std::array<double, 9> H = {};
  std::array<double, 4> qvec = {1.0, 0.0, 0.0, 0.0};
  std::array<double, 3> tvec = {0.0, 0.0, 0.0};

  // The same relation seen from image 2: F and E transposed, H inverted, the pose inverted and
  // the match indices swapped. COLMAP applies this when the pair is stored in the other order.
  TwoViewGeometry Inverted() const;
};

// One row count per image pair, as listed by Database::ReadMatchedPairs() and
// Database::ReadVerifiedPairs().
struct ImagePairCount {
  uint32_t image_id1 = 0;  // Smaller id.
  uint32_t image_id2 = 0;  // Larger id.
  uint32_t num_matches = 0;
};

// A COLMAP 3.8 database file. Movable, not copyable; closes the connection on destruction.
class Database {
 public:
  // Creates a fresh database at `path` with exactly `colmap database_creator`'s schema (tables,
  // constraints, the unique index on images(name)). FailedPrecondition if `path` already exists;
  // IoError if SQLite cannot create it.
  static Expected<Database> Create(const std::string& path);

  // Opens an existing database (e.g. made by `colmap database_creator` or feature_extractor) and
  // checks that the six tables exist with COLMAP 3.8's columns. NotFound if `path` is missing;
  // Corruption if it is not SQLite or lacks a table/column (the message names the table).
  static Expected<Database> Open(const std::string& path, bool read_only = false);

  Database(Database&& other) noexcept;
  Database& operator=(Database&& other) noexcept;
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;
  ~Database();

  const std::string& path() const { return path_; }

  // Groups many writes into one SQLite transaction (much faster for bulk writes; atomic: a crash
  // or Rollback leaves none of them). Not nestable.
  Status BeginTransaction();
  Status CommitTransaction();
  Status RollbackTransaction();

  // --- cameras -----------------------------------------------------------------------------
  // Adds a camera and returns its id: camera.camera_id if non-zero (error if taken), else a new
  // one. `prior_focal_length` tells the mapper to trust the focal length (COLMAP's flag).
  // InvalidArgument if params do not match the model's count.
  Expected<uint32_t> AddCamera(const Camera& camera, bool prior_focal_length = false);
  // Replaces the row of camera.camera_id (NotFound if absent).
  Status UpdateCamera(const Camera& camera, bool prior_focal_length = false);
  Expected<std::map<uint32_t, Camera>> ReadCameras() const;
  Expected<Camera> ReadCamera(uint32_t camera_id) const;  // NotFound if absent.
  Expected<bool> ReadCameraPriorFocalLength(uint32_t camera_id) const;

  // --- images ------------------------------------------------------------------------------
  // Adds an image and returns its id (image.image_id if non-zero, else a new one). Fails if the
  // name or id is taken or the camera does not exist.
  Expected<uint32_t> AddImage(const DatabaseImage& image);
  // Replaces name, camera and priors of image.image_id (NotFound if absent).
  Status UpdateImage(const DatabaseImage& image);
  Expected<std::vector<DatabaseImage>> ReadImages() const;                 // Ascending image_id.
  Expected<DatabaseImage> ReadImage(uint32_t image_id) const;              // NotFound if absent.
  Expected<DatabaseImage> ReadImageByName(const std::string& name) const;  // NotFound if absent.

  // --- keypoints and descriptors -----------------------------------------------------------
  // Writes (inserts or replaces) an image's keypoints. InvalidArgument unless cols is 2, 4 or 6
  // and data.size() == rows * cols.
  Status WriteKeypoints(uint32_t image_id, const KeypointMatrix& keypoints);
  // NotFound if the image has no keypoints row.
  Expected<KeypointMatrix> ReadKeypoints(uint32_t image_id) const;
  // Writes (inserts or replaces) an image's descriptors; data.size() must be rows * cols.
  Status WriteDescriptors(uint32_t image_id, const DescriptorMatrix& descriptors);
  Expected<DescriptorMatrix> ReadDescriptors(uint32_t image_id) const;

  // --- matches and two-view geometries -----------------------------------------------------
  // Writes (inserts or replaces) the raw matches of a pair. Indices refer to image_id1's and
  // image_id2's keypoints in that order; they are stored swapped when image_id1 > image_id2,
  // as COLMAP does. InvalidArgument if image_id1 == image_id2.
  Status WriteMatches(uint32_t image_id1, uint32_t image_id2,
                      const std::vector<FeatureMatch>& matches);
  // Reads them back in the caller's order; NotFound if the pair has no row.
  Expected<std::vector<FeatureMatch>> ReadMatches(uint32_t image_id1, uint32_t image_id2) const;
  // Writes (inserts or replaces) a verified geometry for the pair given in the caller's order;
  // stored as geometry.Inverted() when image_id1 > image_id2.
  Status WriteTwoViewGeometry(uint32_t image_id1, uint32_t image_id2,
                              const TwoViewGeometry& geometry);
  Expected<TwoViewGeometry> ReadTwoViewGeometry(uint32_t image_id1, uint32_t image_id2) const;

  // All pairs with a matches row / a two_view_geometries row, with their row counts, ascending
  // pair_id.
  Expected<std::vector<ImagePairCount>> ReadMatchedPairs() const;
  Expected<std::vector<ImagePairCount>> ReadVerifiedPairs() const;

  // Deletes all rows of matches / two_view_geometries (e.g. before re-matching).
  Status ClearMatches();
  Status ClearTwoViewGeometries();

  // --- counts ------------------------------------------------------------------------------
  Expected<uint64_t> NumCameras() const;
  Expected<uint64_t> NumImages() const;
  Expected<uint64_t> NumKeypoints() const;  // Sum of keypoints.rows over all images.
  Expected<uint64_t> NumDescriptors() const;
  Expected<uint64_t> NumMatchedPairs() const;   // Rows of matches.
  Expected<uint64_t> NumMatches() const;        // Sum of matches.rows.
  Expected<uint64_t> NumVerifiedPairs() const;  // Rows of two_view_geometries with rows > 0.
  Expected<uint64_t> NumInlierMatches() const;  // Sum of two_view_geometries.rows.

 private:
  Database() = default;
  void Close();
  Status Exec(const std::string& sql, const char* what) const;
  Expected<uint64_t> QueryCount(const std::string& sql, const char* table) const;
  Status SqlError(const char* table, const char* action) const;

  std::string path_;
  sqlite3* db_ = nullptr;
};

}  // namespace helimap::colmap
