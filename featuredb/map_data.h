// The in-memory data model of a copter-generated map (CGM): everything a map package holds.
//
// A map package is what the ground segment ships to the rover: the cameras and poses of the aerial
// views, their keypoints and descriptors, the triangulated landmarks with their tracks, the feature
// configuration that produced the descriptors (so that the rover computes exactly the same
// features), an optional geodetic frame, and a spatial tiling with optional per-tile search
// indices, orthophoto patches and an elevation grid. `MapPackage` holds all of it; `WritePackage()`
// (package_writer.h) stores it as one `.hmap` file and `PackageReader` (package_reader.h) maps such
// a file and gives zero-copy views of it. The byte layout is in docs/featuredb_format.md.
//
// Frames and conventions (docs/coordinate_frames.md):
// - The map frame is right-handed, in metres. Image poses are `cam_from_map`: x_cam = R(q) x_map +
// t
//   with q = (qw, qx, qy, qz) a unit Hamilton quaternion, camera axes x right, y down, z forward.
// - Keypoint coordinates use COLMAP's pixel convention: the centre of the top-left pixel is
//   (0.5, 0.5). (cv::KeyPoint uses (0, 0); the features library adds/subtracts 0.5.)
// - Descriptors are stored as contiguous rows of `FeatureConfig::DescriptorBytes()` bytes each, so
// a
//   block of rows can be wrapped by a cv::Mat without copying.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "base/status.h"

namespace helimap {
namespace featuredb {

// ------------------------------------------------------------------------------------------------
// Feature configuration.

// Element type of a descriptor row. The numeric values are stored in the file.
enum class DescriptorType : uint32_t {
  kFloat32 = 1,  // `descriptor_dim` little-endian IEEE floats per row (SURF, SIFT as float).
  kUint8 = 2,    // `descriptor_dim` unsigned bytes per row (SIFT quantized as COLMAP does).
  kBinary = 3,  // `descriptor_dim` bits per row, packed 8 per byte (ORB, AKAZE/MLDB); dim % 8 == 0.
};

// "float32", "uint8" or "binary".
const char* DescriptorTypeName(DescriptorType type);
// Parses a name returned by DescriptorTypeName(); InvalidArgument otherwise.
Expected<DescriptorType> DescriptorTypeFromName(const std::string& name);
// Bytes of one descriptor row: 4*dim (float32), dim (uint8), dim/8 (binary).
size_t DescriptorRowBytes(DescriptorType type, uint32_t dim);

// Everything a localizer needs to compute the same features as the map builder did. The parameter
// list is ordered and free-form (names and values as text, e.g. {"hessian_threshold", "6000"}), so
// that new extractor parameters need no format change; the features library owns their meaning.
struct FeatureConfig {
  std::string extractor;              // Detector/descriptor family, e.g. "SURF", "SIFT", "ORB".
  std::string equalization = "none";  // Contrast step before detection, e.g. "global_luma".
  DescriptorType descriptor_type = DescriptorType::kFloat32;  // Element type of a row.
  uint32_t descriptor_dim = 0;  // Elements per row (bits for kBinary), e.g. 64 for SURF.
  std::vector<std::pair<std::string, std::string>> parameters;  // Ordered (name, value) pairs.

  // Bytes of one descriptor row, DescriptorRowBytes(descriptor_type, descriptor_dim).
  size_t DescriptorBytes() const { return DescriptorRowBytes(descriptor_type, descriptor_dim); }
  // The value of parameter `name`, or nullptr when absent. The pointer is valid until `parameters`
  // changes.
  const std::string* FindParameter(const std::string& name) const;
  // Sets (or replaces, keeping its position) parameter `name`.
  void SetParameter(const std::string& name, const std::string& value);
  // Rejects an empty extractor, dim 0 or > 65536, a binary dim not a multiple of 8, duplicate or
  // empty parameter names; the message names the field.
  Status Check() const;

  bool operator==(const FeatureConfig& o) const;
  bool operator!=(const FeatureConfig& o) const { return !(*this == o); }
};

// ------------------------------------------------------------------------------------------------
// Geodetic frame.

// A reference ellipsoid: semi-major axis a and flattening f.
struct Ellipsoid {
  std::string name = "WGS84";      // "WGS84", "Mars2000" or any user name.
  double a_m = 6378137.0;          // Semi-major axis, metres.
  double f = 1.0 / 298.257223563;  // Flattening (a - b) / a, dimensionless; 0 for a sphere.

  static Ellipsoid Wgs84();
  // IAU Mars 2000 ellipsoid: a = 3396190 m, b = 3376200 m (1/f = 169.894447).
  static Ellipsoid Mars();
  bool operator==(const Ellipsoid& o) const;
};

// How the map frame relates to the planet. With `has_geo == false` the map is local (only metres,
// no georeference) and the remaining fields are ignored. Otherwise
//   x_enu = scale * R(q) * x_map + t
// maps a map-frame point to the local East-North-Up frame whose origin is the geodetic point
// (origin_lat_deg, origin_lon_deg, origin_alt_m) on `ellipsoid`.
struct GeoFrame {
  bool has_geo = false;             // False: a local map without georeference.
  Ellipsoid ellipsoid;              // Reference ellipsoid of the origin.
  double origin_lat_deg = 0.0;      // Geodetic latitude of the ENU origin, degrees.
  double origin_lon_deg = 0.0;      // Longitude of the ENU origin, degrees east.
  double origin_alt_m = 0.0;        // Height above the ellipsoid, metres.
  double enu_from_map_scale = 1.0;  // Similarity scale, dimensionless (> 0).
  std::array<double, 4> enu_from_map_q = {1, 0, 0, 0};  // Rotation (qw, qx, qy, qz), unit.
  std::array<double, 3> enu_from_map_t = {0, 0, 0};     // Translation, metres in ENU.

  // Rejects a non-unit quaternion, scale <= 0, a_m <= 0, f outside [0, 1), |lat| > 90.
  Status Check() const;
  bool operator==(const GeoFrame& o) const;
};

// ------------------------------------------------------------------------------------------------
// Cameras.

// Camera models with COLMAP's numbering (colmap/base/camera_models.h); the number is stored.
enum class CameraModel : int32_t {
  kSimplePinhole = 0,  // f, cx, cy
  kPinhole = 1,        // fx, fy, cx, cy
  kSimpleRadial = 2,   // f, cx, cy, k
  kRadial = 3,         // f, cx, cy, k1, k2
  kOpenCV = 4,         // fx, fy, cx, cy, k1, k2, p1, p2
  kOpenCVFisheye = 5,  // fx, fy, cx, cy, k1, k2, k3, k4
  kFullOpenCV = 6,     // fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6
};

// COLMAP's name, e.g. "OPENCV"; "UNKNOWN" for a value outside the enum.
const char* CameraModelName(CameraModel model);
// Parses a COLMAP model name ("PINHOLE", ...); InvalidArgument for others.
Expected<CameraModel> CameraModelFromName(const std::string& name);
// Number of parameters of `model` (see the enum), or 0 for an unknown value.
int CameraModelNumParams(CameraModel model);

// An intrinsic calibration, shared by the images that reference its id.
struct Camera {
  uint32_t camera_id = 0;                     // Unique within the package.
  CameraModel model = CameraModel::kPinhole;  // COLMAP model.
  uint32_t width = 0;                         // Image width, pixels.
  uint32_t height = 0;                        // Image height, pixels.
  std::vector<double> params;                 // In COLMAP order; pixels, COLMAP pixel convention.

  bool operator==(const Camera& o) const;
};

// ------------------------------------------------------------------------------------------------
// Images and keypoints.

// Landmark id of a keypoint that belongs to no landmark.
inline constexpr uint64_t kNoLandmark = ~uint64_t{0};

// One keypoint. This exact 32-byte layout is stored in the file, so the reader returns spans of it
// without copying (little-endian hosts only).
struct Keypoint {
  float x = 0;      // Column, pixels, COLMAP convention (top-left pixel centre at 0.5).
  float y = 0;      // Row, pixels, COLMAP convention.
  float scale = 0;  // Diameter of the feature's neighbourhood, pixels (cv::KeyPoint::size).
  float orientation_deg = -1;  // Dominant orientation, degrees in [0, 360) (cv::KeyPoint::angle);
                               // -1 when the extractor is upright.
  float response = 0;          // Detector response (cv::KeyPoint::response), extractor units.
  int16_t octave = 0;          // Pyramid octave (cv::KeyPoint::octave, truncated to 16 bits).
  int16_t class_id = 0;        // Extractor-specific class (SURF: sign of the Laplacian, +1/-1).
  uint64_t landmark_id = kNoLandmark;  // Landmark this keypoint observes, or kNoLandmark.

  bool operator==(const Keypoint& o) const;
};
static_assert(sizeof(Keypoint) == 32, "Keypoint is a file record");

// A GPS-like position prior of an image (from EXIF or telemetry).
struct GpsPrior {
  double lat_deg = 0.0;            // Geodetic latitude, degrees (on the package's ellipsoid).
  double lon_deg = 0.0;            // Longitude, degrees east.
  double alt_m = 0.0;              // Height above the ellipsoid, metres.
  double horizontal_std_m = -1.0;  // 1-sigma horizontal error, metres; < 0 when unknown.
  double vertical_std_m = -1.0;    // 1-sigma vertical error, metres; < 0 when unknown.

  bool operator==(const GpsPrior& o) const;
};

// An aerial view of the map with its pose, keypoints and descriptors.
struct MapImage {
  uint32_t image_id = 0;   // Unique within the package.
  std::string name;        // File name relative to the image root, UTF-8.
  uint32_t camera_id = 0;  // Id of an entry of MapPackage::cameras.
  std::array<double, 4> cam_from_map_q = {1, 0, 0, 0};  // Rotation (qw, qx, qy, qz), unit.
  std::array<double, 3> cam_from_map_t = {0, 0, 0};     // Translation, metres.
  std::optional<double> capture_time_s;  // Capture time, seconds (Unix time or flight time).
  std::optional<GpsPrior> gps_prior;     // Position prior when known.
  std::vector<Keypoint> keypoints;       // In extraction order; index = keypoint index.
  // keypoints.size() rows of FeatureConfig::DescriptorBytes() bytes, row i for keypoint i.
  std::vector<uint8_t> descriptors;

  bool operator==(const MapImage& o) const;
};

// The camera centre of `image` in the map frame, metres: -R^T t of cam_from_map (R from the
// quaternion, normalized here).
std::array<double, 3> CameraCentre(const MapImage& image);

// ------------------------------------------------------------------------------------------------
// Landmarks.

// One observation of a landmark: keypoint `keypoint_index` of image `image_id`. 8-byte file record.
struct TrackElement {
  uint32_t image_id = 0;
  uint32_t keypoint_index = 0;
  bool operator==(const TrackElement& o) const {
    return image_id == o.image_id && keypoint_index == o.keypoint_index;
  }
};
static_assert(sizeof(TrackElement) == 8, "TrackElement is a file record");

// A triangulated 3-D point of the map.
struct Landmark {
  uint64_t landmark_id = 0;                    // Unique within the package; never kNoLandmark.
  std::array<double, 3> position = {0, 0, 0};  // Map frame, metres.
  std::array<uint8_t, 3> color = {0, 0, 0};    // RGB, 0..255.
  float mean_reprojection_error_px = 0;        // Mean over the track, pixels.
  std::vector<TrackElement> track;             // Observations.
  // Exactly FeatureConfig::DescriptorBytes() bytes: the descriptor used to match against this
  // landmark (e.g. the track's medoid or the first observation's descriptor).
  std::vector<uint8_t> descriptor;

  bool operator==(const Landmark& o) const;
};

// ------------------------------------------------------------------------------------------------
// Tiles, orthophoto patches, elevation.

// A regular grid over the map's x/y plane. Tile (col, row) covers
// [origin_x_m + col*tile_size_x_m, +tile_size_x_m) x [origin_y_m + row*tile_size_y_m,
// +tile_size_y_m). An untiled package has a 1x1 grid whose single tile holds every landmark and
// image.
struct TileGrid {
  double origin_x_m = 0.0;     // Map-frame x of the grid's minimum corner, metres.
  double origin_y_m = 0.0;     // Map-frame y of the grid's minimum corner, metres.
  double tile_size_x_m = 1.0;  // Tile extent along x, metres (> 0).
  double tile_size_y_m = 1.0;  // Tile extent along y, metres (> 0).
  uint32_t num_cols = 0;       // Tiles along x.
  uint32_t num_rows = 0;       // Tiles along y.

  bool operator==(const TileGrid& o) const;
};

// One tile: which landmarks and images it holds and the prebuilt data the localizer searches.
// Blobs are opaque bytes whose meaning is given by their name fields; the features library
// (descriptor encodings, index kinds) and the tiler (orthophoto patches) own those meanings.
struct Tile {
  uint32_t col = 0;                         // Grid column, < TileGrid::num_cols.
  uint32_t row = 0;                         // Grid row, < TileGrid::num_rows.
  std::vector<uint32_t> landmark_indices;   // Indices into MapPackage::landmarks (not ids).
  std::vector<uint32_t> image_ids;          // Ids of the map images that see this tile.
  std::string descriptor_encoding;          // e.g. "raw", "pq8"; empty when none.
  std::vector<uint8_t> codebook;            // Encoding codebook (e.g. PQ centroids); may be empty.
  std::vector<uint8_t> search_descriptors;  // Tile's landmark descriptors in that encoding.
  std::string index_kind;                   // e.g. "flann_kdtree", "hnsw"; empty when none.
  std::vector<uint8_t> index_blob;          // Serialized nearest-neighbour index; may be empty.
  std::string ortho_format;                 // Encoding of ortho_patch, e.g. "png"; empty when none.
  std::vector<uint8_t> ortho_patch;         // Encoded orthophoto patch of this tile; may be empty.
  // x_map = a*u + b*v + c, y_map = d*u + e*v + f for pixel (u, v) of the patch in COLMAP pixel
  // convention; {a, b, c, d, e, f}.
  std::array<double, 6> map_from_pixel = {1, 0, 0, 0, 1, 0};

  bool operator==(const Tile& o) const;
};

// A regular grid of terrain heights in the map frame: cell (col, row) has its centre at
// (origin_x_m + col*cell_size_m, origin_y_m + row*cell_size_m) and height
// heights_m[row*num_cols+col].
struct ElevationModel {
  double origin_x_m = 0.0;       // Map-frame x of the centre of cell (0, 0), metres.
  double origin_y_m = 0.0;       // Map-frame y of the centre of cell (0, 0), metres.
  double cell_size_m = 1.0;      // Cell spacing, metres (> 0).
  uint32_t num_cols = 0;         // Cells along x.
  uint32_t num_rows = 0;         // Cells along y.
  std::vector<float> heights_m;  // num_rows*num_cols map-frame z values, metres; NaN = unknown.

  bool operator==(const ElevationModel& o) const;  // NaN equals NaN here.
};

// ------------------------------------------------------------------------------------------------
// The package.

// Provenance of the package.
struct PackageMetadata {
  std::string package_id;            // 32 lowercase hex digits (128 bits), unique per write.
  int64_t creation_time_unix_s = 0;  // When the package was written, seconds since 1970 UTC.
  std::string producer;      // Producing program and version, e.g. "helimap 0.1.0 mapbuilder".
  std::string dataset_name;  // Source data set, e.g. "caliterra".
  uint32_t source_image_count = 0;  // Images offered to the builder (registered or not).
  std::vector<std::pair<std::string, std::string>> extra;  // Free-form ordered (key, value) pairs.

  bool operator==(const PackageMetadata& o) const;
};

// Everything a package holds. Plain data; validate with ValidatePackage() (package_writer.h).
struct MapPackage {
  PackageMetadata metadata;
  FeatureConfig feature_config;
  GeoFrame geo_frame;
  std::vector<Camera> cameras;
  std::vector<MapImage> images;
  std::vector<Landmark> landmarks;
  TileGrid tile_grid;
  std::vector<Tile> tiles;
  std::optional<ElevationModel> elevation;

  bool operator==(const MapPackage& o) const;
  bool operator!=(const MapPackage& o) const { return !(*this == o); }
};

// Replaces `package->tile_grid` and `package->tiles` by those of an untiled package: a 1x1 grid
// covering the landmarks' x/y bounding box (or [0,1]^2 when there are none) and one tile listing
// every landmark and image, with no blobs.
void MakeSingleTile(MapPackage* package);

}  // namespace featuredb
}  // namespace helimap
