#include "featuredb/map_data.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <set>

namespace helimap {
namespace featuredb {

const char* DescriptorTypeName(DescriptorType type) {
  switch (type) {
    case DescriptorType::kFloat32:
      return "float32";
    case DescriptorType::kUint8:
      return "uint8";
    case DescriptorType::kBinary:
      return "binary";
  }
  return "unknown";
}

Expected<DescriptorType> DescriptorTypeFromName(const std::string& name) {
  if (name == "float32") return DescriptorType::kFloat32;
  if (name == "uint8") return DescriptorType::kUint8;
  if (name == "binary") return DescriptorType::kBinary;
  return Status::InvalidArgument("unknown descriptor type '" + name +
                                 "' (expected float32, uint8 or binary)");
}

size_t DescriptorRowBytes(DescriptorType type, uint32_t dim) {
  switch (type) {
    case DescriptorType::kFloat32:
      return size_t{4} * dim;
    case DescriptorType::kUint8:
      return dim;
    case DescriptorType::kBinary:
      return dim / 8;
  }
  return 0;
}

const std::string* FeatureConfig::FindParameter(const std::string& name) const {
  for (const auto& [key, value] : parameters) {
    if (key == name) return &value;
  }
  return nullptr;
}

void FeatureConfig::SetParameter(const std::string& name, const std::string& value) {
  for (auto& [key, v] : parameters) {
    if (key == name) {
      v = value;
      return;
    }
  }
  parameters.emplace_back(name, value);
}

Status FeatureConfig::Check() const {
  if (extractor.empty()) return Status::InvalidArgument("FeatureConfig.extractor is empty");
  if (descriptor_type != DescriptorType::kFloat32 && descriptor_type != DescriptorType::kUint8 &&
      descriptor_type != DescriptorType::kBinary) {
    return Status::InvalidArgument("FeatureConfig.descriptor_type has unknown value " +
                                   std::to_string(static_cast<uint32_t>(descriptor_type)));
  }
  if (descriptor_dim == 0 || descriptor_dim > 65536) {
    return Status::InvalidArgument("FeatureConfig.descriptor_dim must be in [1, 65536], got " +
                                   std::to_string(descriptor_dim));
  }
  if (descriptor_type == DescriptorType::kBinary && descriptor_dim % 8 != 0) {
    return Status::InvalidArgument(
        "FeatureConfig.descriptor_dim of a binary descriptor must be a multiple of 8 bits, got " +
        std::to_string(descriptor_dim));
  }
  std::set<std::string> names;
  for (const auto& [key, value] : parameters) {
    if (key.empty()) return Status::InvalidArgument("FeatureConfig.parameters has an empty name");
    if (!names.insert(key).second) {
      return Status::InvalidArgument("FeatureConfig.parameters has duplicate name '" + key + "'");
    }
  }
  return Status::Ok();
}

bool FeatureConfig::operator==(const FeatureConfig& o) const {
  return extractor == o.extractor && equalization == o.equalization &&
         descriptor_type == o.descriptor_type && descriptor_dim == o.descriptor_dim &&
         parameters == o.parameters;
}

Ellipsoid Ellipsoid::Wgs84() { return Ellipsoid{"WGS84", 6378137.0, 1.0 / 298.257223563}; }

// IAU 2000: a = 3396.19 km, b = 3376.20 km (the same constants as sim/ and mapbuilder/).
Ellipsoid Ellipsoid::Mars() {
  return Ellipsoid{"Mars2000", 3396190.0, (3396190.0 - 3376200.0) / 3396190.0};
}

bool Ellipsoid::operator==(const Ellipsoid& o) const {
  return name == o.name && a_m == o.a_m && f == o.f;
}

Status GeoFrame::Check() const {
  if (!has_geo) return Status::Ok();
  if (!(ellipsoid.a_m > 0) || !std::isfinite(ellipsoid.a_m)) {
    return Status::InvalidArgument("GeoFrame.ellipsoid.a_m must be positive");
  }
  if (!(ellipsoid.f >= 0 && ellipsoid.f < 1)) {
    return Status::InvalidArgument("GeoFrame.ellipsoid.f must be in [0, 1)");
  }
  if (!(std::abs(origin_lat_deg) <= 90)) {
    return Status::InvalidArgument("GeoFrame.origin_lat_deg must be in [-90, 90]");
  }
  if (!std::isfinite(origin_lon_deg) || !std::isfinite(origin_alt_m)) {
    return Status::InvalidArgument("GeoFrame.origin_lon_deg/origin_alt_m must be finite");
  }
  if (!(enu_from_map_scale > 0) || !std::isfinite(enu_from_map_scale)) {
    return Status::InvalidArgument("GeoFrame.enu_from_map_scale must be positive");
  }
  double n2 = 0;
  for (double v : enu_from_map_q) n2 += v * v;
  if (!(std::abs(std::sqrt(n2) - 1.0) < 1e-3)) {
    return Status::InvalidArgument("GeoFrame.enu_from_map_q is not a unit quaternion");
  }
  for (double v : enu_from_map_t) {
    if (!std::isfinite(v)) return Status::InvalidArgument("GeoFrame.enu_from_map_t is not finite");
  }
  return Status::Ok();
}

bool GeoFrame::operator==(const GeoFrame& o) const {
  return has_geo == o.has_geo && ellipsoid == o.ellipsoid && origin_lat_deg == o.origin_lat_deg &&
         origin_lon_deg == o.origin_lon_deg && origin_alt_m == o.origin_alt_m &&
         enu_from_map_scale == o.enu_from_map_scale && enu_from_map_q == o.enu_from_map_q &&
         enu_from_map_t == o.enu_from_map_t;
}

const char* CameraModelName(CameraModel model) {
  switch (model) {
    case CameraModel::kSimplePinhole:
      return "SIMPLE_PINHOLE";
    case CameraModel::kPinhole:
      return "PINHOLE";
    case CameraModel::kSimpleRadial:
      return "SIMPLE_RADIAL";
    case CameraModel::kRadial:
      return "RADIAL";
    case CameraModel::kOpenCV:
      return "OPENCV";
    case CameraModel::kOpenCVFisheye:
      return "OPENCV_FISHEYE";
    case CameraModel::kFullOpenCV:
      return "FULL_OPENCV";
  }
  return "UNKNOWN";
}

Expected<CameraModel> CameraModelFromName(const std::string& name) {
  for (int i = 0; i <= 6; ++i) {
    const auto model = static_cast<CameraModel>(i);
    if (name == CameraModelName(model)) return model;
  }
  return Status::InvalidArgument("unknown camera model '" + name + "'");
}

int CameraModelNumParams(CameraModel model) {
  switch (model) {
    case CameraModel::kSimplePinhole:
      return 3;
    case CameraModel::kPinhole:
      return 4;
    case CameraModel::kSimpleRadial:
      return 4;
    case CameraModel::kRadial:
      return 5;
    case CameraModel::kOpenCV:
      return 8;
    case CameraModel::kOpenCVFisheye:
      return 8;
    case CameraModel::kFullOpenCV:
      return 12;
  }
  return 0;
}

bool Camera::operator==(const Camera& o) const {
  return camera_id == o.camera_id && model == o.model && width == o.width && height == o.height &&
         params == o.params;
}

bool Keypoint::operator==(const Keypoint& o) const {
  return x == o.x && y == o.y && scale == o.scale && orientation_deg == o.orientation_deg &&
         response == o.response && octave == o.octave && class_id == o.class_id &&
         landmark_id == o.landmark_id;
}

bool GpsPrior::operator==(const GpsPrior& o) const {
  return lat_deg == o.lat_deg && lon_deg == o.lon_deg && alt_m == o.alt_m &&
         horizontal_std_m == o.horizontal_std_m && vertical_std_m == o.vertical_std_m;
}

std::array<double, 3> CameraCentre(const MapImage& image) {
  const auto& q = image.cam_from_map_q;
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  const double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
  // Rows of R (cam_from_map); the centre is -R^T t, i.e. minus t combined with R's columns.
  const double r[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)},
                          {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)},
                          {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}};
  const auto& t = image.cam_from_map_t;
  std::array<double, 3> c{};
  for (int j = 0; j < 3; ++j) c[j] = -(r[0][j] * t[0] + r[1][j] * t[1] + r[2][j] * t[2]);
  return c;
}

bool MapImage::operator==(const MapImage& o) const {
  return image_id == o.image_id && name == o.name && camera_id == o.camera_id &&
         cam_from_map_q == o.cam_from_map_q && cam_from_map_t == o.cam_from_map_t &&
         capture_time_s == o.capture_time_s && gps_prior == o.gps_prior &&
         keypoints == o.keypoints && descriptors == o.descriptors;
}

bool Landmark::operator==(const Landmark& o) const {
  return landmark_id == o.landmark_id && position == o.position && color == o.color &&
         mean_reprojection_error_px == o.mean_reprojection_error_px && track == o.track &&
         descriptor == o.descriptor;
}

bool TileGrid::operator==(const TileGrid& o) const {
  return origin_x_m == o.origin_x_m && origin_y_m == o.origin_y_m &&
         tile_size_x_m == o.tile_size_x_m && tile_size_y_m == o.tile_size_y_m &&
         num_cols == o.num_cols && num_rows == o.num_rows;
}

bool Tile::operator==(const Tile& o) const {
  return col == o.col && row == o.row && landmark_indices == o.landmark_indices &&
         image_ids == o.image_ids && descriptor_encoding == o.descriptor_encoding &&
         codebook == o.codebook && search_descriptors == o.search_descriptors &&
         index_kind == o.index_kind && index_blob == o.index_blob &&
         ortho_format == o.ortho_format && ortho_patch == o.ortho_patch &&
         map_from_pixel == o.map_from_pixel;
}

bool ElevationModel::operator==(const ElevationModel& o) const {
  if (!(origin_x_m == o.origin_x_m && origin_y_m == o.origin_y_m && cell_size_m == o.cell_size_m &&
        num_cols == o.num_cols && num_rows == o.num_rows &&
        heights_m.size() == o.heights_m.size())) {
    return false;
  }
  // Bitwise, so that NaN (unknown) cells compare equal.
  return heights_m.empty() ||
         std::memcmp(heights_m.data(), o.heights_m.data(), heights_m.size() * sizeof(float)) == 0;
}

bool PackageMetadata::operator==(const PackageMetadata& o) const {
  return package_id == o.package_id && creation_time_unix_s == o.creation_time_unix_s &&
         producer == o.producer && dataset_name == o.dataset_name &&
         source_image_count == o.source_image_count && extra == o.extra;
}

bool MapPackage::operator==(const MapPackage& o) const {
  return metadata == o.metadata && feature_config == o.feature_config && geo_frame == o.geo_frame &&
         cameras == o.cameras && images == o.images && landmarks == o.landmarks &&
         tile_grid == o.tile_grid && tiles == o.tiles && elevation == o.elevation;
}

void MakeSingleTile(MapPackage* package) {
  double min_x = std::numeric_limits<double>::infinity(), min_y = min_x;
  double max_x = -min_x, max_y = -min_x;
  for (const Landmark& l : package->landmarks) {
    min_x = std::min(min_x, l.position[0]);
    min_y = std::min(min_y, l.position[1]);
    max_x = std::max(max_x, l.position[0]);
    max_y = std::max(max_y, l.position[1]);
  }
  TileGrid grid;
  if (package->landmarks.empty()) {
    grid.origin_x_m = 0;
    grid.origin_y_m = 0;
    grid.tile_size_x_m = 1;
    grid.tile_size_y_m = 1;
  } else {
    // The grid's cell is half-open, so widen by a hair to include the maximum.
    grid.origin_x_m = min_x;
    grid.origin_y_m = min_y;
    grid.tile_size_x_m = std::max(1e-3, (max_x - min_x) * (1 + 1e-9) + 1e-6);
    grid.tile_size_y_m = std::max(1e-3, (max_y - min_y) * (1 + 1e-9) + 1e-6);
  }
  grid.num_cols = 1;
  grid.num_rows = 1;
  Tile tile;
  tile.landmark_indices.resize(package->landmarks.size());
  for (size_t i = 0; i < package->landmarks.size(); ++i) {
    tile.landmark_indices[i] = static_cast<uint32_t>(i);
  }
  for (const MapImage& image : package->images) tile.image_ids.push_back(image.image_id);
  package->tile_grid = grid;
  package->tiles.clear();
  package->tiles.push_back(std::move(tile));
}

}  // namespace featuredb
}  // namespace helimap
