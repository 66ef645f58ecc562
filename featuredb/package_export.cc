#include "featuredb/package_export.h"

#include <Eigen/Geometry>
#include <cstring>
#include <iomanip>
#include <sstream>

#include "base/file_util.h"

namespace helimap {
namespace featuredb {
namespace {

using nlohmann::json;

json Array3(const std::array<double, 3>& v) { return json::array({v[0], v[1], v[2]}); }

std::string JoinPath(const std::string& dir, const std::string& name) {
  return dir.empty() || dir.back() == '/' ? dir + name : dir + "/" + name;
}

// Camera centre in the map frame: -R^T t.
std::array<double, 3> CameraCentre(const double q[4], const double t[3]) {
  const Eigen::Quaterniond rotation(q[0], q[1], q[2], q[3]);
  const Eigen::Vector3d c =
      -(rotation.normalized().toRotationMatrix().transpose() * Eigen::Vector3d(t[0], t[1], t[2]));
  return {c.x(), c.y(), c.z()};
}

}  // namespace

Expected<json> PackageSummaryJson(const PackageReader& reader) {
  json j;
  const PackageMetadata& m = reader.metadata();
  j["file"] = reader.path();
  j["format_version"] =
      std::to_string(reader.version_major()) + "." + std::to_string(reader.version_minor());
  j["file_size_bytes"] = reader.file_size();
  j["package_id"] = m.package_id;
  j["creation_time_unix_s"] = m.creation_time_unix_s;
  j["producer"] = m.producer;
  j["dataset_name"] = m.dataset_name;
  j["source_image_count"] = m.source_image_count;
  json extra = json::object();
  for (const auto& [k, v] : m.extra) extra[k] = v;
  j["extra"] = extra;
  j["counts"] = {{"cameras", reader.cameras().size()},
                 {"images", reader.num_images()},
                 {"keypoints", reader.num_keypoints()},
                 {"landmarks", reader.num_landmarks()},
                 {"track_elements", reader.num_track_elements()},
                 {"tiles", reader.num_tiles()}};
  const Extent& e = reader.extent();
  j["extent_m"] =
      e.empty() ? json(nullptr) : json{{"min", Array3(e.min_m)}, {"max", Array3(e.max_m)}};
  const GeoFrame& g = reader.geo_frame();
  if (g.has_geo) {
    j["geo_frame"] = {
        {"ellipsoid", {{"name", g.ellipsoid.name}, {"a_m", g.ellipsoid.a_m}, {"f", g.ellipsoid.f}}},
        {"origin",
         {{"lat_deg", g.origin_lat_deg}, {"lon_deg", g.origin_lon_deg}, {"alt_m", g.origin_alt_m}}},
        {"enu_from_map",
         {{"scale", g.enu_from_map_scale},
          {"q", json::array({g.enu_from_map_q[0], g.enu_from_map_q[1], g.enu_from_map_q[2],
                             g.enu_from_map_q[3]})},
          {"t", Array3(g.enu_from_map_t)}}}};
  } else {
    j["geo_frame"] = nullptr;
  }
  const FeatureConfig& f = reader.feature_config();
  json params = json::array();
  for (const auto& [k, v] : f.parameters) params.push_back({k, v});
  j["feature_config"] = {{"extractor", f.extractor},
                         {"equalization", f.equalization},
                         {"descriptor_type", DescriptorTypeName(f.descriptor_type)},
                         {"descriptor_dim", f.descriptor_dim},
                         {"descriptor_bytes", f.DescriptorBytes()},
                         {"parameters", params}};
  json cameras = json::array();
  for (const Camera& c : reader.cameras()) {
    cameras.push_back({{"camera_id", c.camera_id},
                       {"model", CameraModelName(c.model)},
                       {"width", c.width},
                       {"height", c.height},
                       {"params", c.params}});
  }
  j["cameras"] = cameras;
  const TileGrid& grid = reader.tile_grid();
  json tiles = json::array();
  for (size_t i = 0; i < reader.num_tiles(); ++i) {
    HELIMAP_ASSIGN_OR_RETURN(TileView t, reader.Tile(i));
    tiles.push_back({{"col", t.col},
                     {"row", t.row},
                     {"landmarks", t.landmark_indices.size()},
                     {"images", t.image_ids.size()},
                     {"descriptor_encoding", std::string(t.descriptor_encoding)},
                     {"codebook_bytes", t.codebook.size()},
                     {"search_descriptor_bytes", t.search_descriptors.size()},
                     {"index_kind", std::string(t.index_kind)},
                     {"index_bytes", t.index_blob.size()},
                     {"ortho_format", std::string(t.ortho_format)},
                     {"ortho_bytes", t.ortho_patch.size()}});
  }
  j["tile_grid"] = {{"origin_m", json::array({grid.origin_x_m, grid.origin_y_m})},
                    {"tile_size_m", json::array({grid.tile_size_x_m, grid.tile_size_y_m})},
                    {"cols", grid.num_cols},
                    {"rows", grid.num_rows},
                    {"tiles", tiles}};
  j["has_elevation"] = reader.has_elevation();
  json sections = json::array();
  for (const SectionInfo& s : reader.sections()) {
    sections.push_back(
        {{"name", s.name}, {"offset", s.offset}, {"size_bytes", s.size}, {"count", s.count}});
  }
  j["sections"] = sections;
  return j;
}

Expected<std::string> PackageSummaryText(const PackageReader& reader) {
  HELIMAP_ASSIGN_OR_RETURN(json j, PackageSummaryJson(reader));
  std::ostringstream out;
  out << std::setprecision(10);
  out << "file            " << reader.path() << " (" << reader.file_size() << " bytes, format "
      << j["format_version"].get<std::string>() << ")\n";
  const PackageMetadata& m = reader.metadata();
  out << "package id      " << m.package_id << "\n";
  out << "created         " << m.creation_time_unix_s << " (unix s) by '" << m.producer << "'\n";
  out << "dataset         '" << m.dataset_name << "', " << m.source_image_count
      << " source images\n";
  out << "counts          " << reader.cameras().size() << " cameras, " << reader.num_images()
      << " images, " << reader.num_keypoints() << " keypoints, " << reader.num_landmarks()
      << " landmarks, " << reader.num_track_elements() << " track elements, " << reader.num_tiles()
      << " tiles\n";
  const Extent& e = reader.extent();
  if (e.empty()) {
    out << "extent          (no landmarks)\n";
  } else {
    out << "extent (m)      x [" << e.min_m[0] << ", " << e.max_m[0] << "]  y [" << e.min_m[1]
        << ", " << e.max_m[1] << "]  z [" << e.min_m[2] << ", " << e.max_m[2] << "]\n";
  }
  const GeoFrame& g = reader.geo_frame();
  if (g.has_geo) {
    out << "geo frame       " << g.ellipsoid.name << " (a " << g.ellipsoid.a_m << " m, 1/f "
        << (g.ellipsoid.f > 0 ? 1.0 / g.ellipsoid.f : 0.0) << "), origin " << g.origin_lat_deg
        << " deg, " << g.origin_lon_deg << " deg, " << g.origin_alt_m << " m; enu_from_map scale "
        << g.enu_from_map_scale << "\n";
  } else {
    out << "geo frame       none (local map)\n";
  }
  const FeatureConfig& f = reader.feature_config();
  out << "features        " << f.extractor << ", equalization " << f.equalization << ", "
      << f.descriptor_dim << " x " << DescriptorTypeName(f.descriptor_type) << " ("
      << f.DescriptorBytes() << " bytes)\n";
  for (const auto& [k, v] : f.parameters) out << "  " << k << " = " << v << "\n";
  const TileGrid& grid = reader.tile_grid();
  out << "tile grid       " << grid.num_cols << " x " << grid.num_rows << " tiles of "
      << grid.tile_size_x_m << " x " << grid.tile_size_y_m << " m from (" << grid.origin_x_m << ", "
      << grid.origin_y_m << "), " << reader.num_tiles() << " stored\n";
  for (const json& t : j["tile_grid"]["tiles"]) {
    out << "  tile (" << t["col"] << ", " << t["row"] << "): " << t["landmarks"] << " landmarks, "
        << t["images"] << " images, index '" << t["index_kind"].get<std::string>() << "' "
        << t["index_bytes"] << " B, encoding '" << t["descriptor_encoding"].get<std::string>()
        << "', ortho " << t["ortho_bytes"] << " B\n";
  }
  out << "elevation       " << (reader.has_elevation() ? "yes" : "no") << "\n";
  out << "sections        name      offset        bytes        count\n";
  for (const SectionInfo& s : reader.sections()) {
    out << "                " << s.name << std::setw(12) << s.offset << std::setw(13) << s.size
        << std::setw(13) << s.count << "\n";
  }
  return out.str();
}

Expected<colmap::Reconstruction> ToColmapReconstruction(const PackageReader& reader) {
  colmap::Reconstruction rec;
  for (const Camera& c : reader.cameras()) {
    colmap::Camera cc;
    cc.camera_id = c.camera_id;
    cc.model_id = static_cast<colmap::CameraModelId>(static_cast<int32_t>(c.model));
    cc.width = c.width;
    cc.height = c.height;
    cc.params = c.params;
    rec.cameras[c.camera_id] = cc;
  }
  for (size_t i = 0; i < reader.num_images(); ++i) {
    HELIMAP_ASSIGN_OR_RETURN(ImageView v, reader.Image(i));
    colmap::Image image;
    image.image_id = v.record->image_id;
    image.camera_id = v.record->camera_id;
    image.name = std::string(v.name);
    for (int k = 0; k < 4; ++k) image.qvec[k] = v.record->cam_from_map_q[k];
    for (int k = 0; k < 3; ++k) image.tvec[k] = v.record->cam_from_map_t[k];
    image.points2d.reserve(v.keypoints.size());
    for (const Keypoint& kp : v.keypoints) {
      colmap::Point2D p;
      p.x = kp.x;
      p.y = kp.y;
      if (kp.landmark_id != kNoLandmark) {
        if (kp.landmark_id > static_cast<uint64_t>(INT64_MAX)) {
          return Status::InvalidArgument(reader.path() + ": landmark id " +
                                         std::to_string(kp.landmark_id) +
                                         " does not fit a COLMAP point3D id");
        }
        p.point3d_id = static_cast<int64_t>(kp.landmark_id);
      }
      image.points2d.push_back(p);
    }
    rec.images[image.image_id] = std::move(image);
  }
  HELIMAP_ASSIGN_OR_RETURN(Span<format::LandmarkRecord> landmarks, reader.Landmarks());
  for (size_t i = 0; i < landmarks.size(); ++i) {
    const format::LandmarkRecord& r = landmarks[i];
    if (r.landmark_id > static_cast<uint64_t>(INT64_MAX)) {
      return Status::InvalidArgument(reader.path() + ": landmark id " +
                                     std::to_string(r.landmark_id) +
                                     " does not fit a COLMAP point3D id");
    }
    colmap::Point3D p;
    p.point3d_id = static_cast<int64_t>(r.landmark_id);
    for (int k = 0; k < 3; ++k) p.xyz[k] = r.position[k];
    for (int k = 0; k < 3; ++k) p.rgb[k] = r.color[k];
    p.error = r.mean_reprojection_error_px;
    HELIMAP_ASSIGN_OR_RETURN(Span<TrackElement> track, reader.LandmarkTrack(i));
    for (const TrackElement& e : track) p.track.push_back({e.image_id, e.keypoint_index});
    rec.points3d[p.point3d_id] = std::move(p);
  }
  return rec;
}

Status ExportPly(const PackageReader& reader, const std::string& dir) {
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(dir));
  HELIMAP_ASSIGN_OR_RETURN(Span<format::LandmarkRecord> landmarks, reader.Landmarks());
  std::string out = "ply\nformat binary_little_endian 1.0\ncomment helimap map package " +
                    reader.metadata().package_id +
                    " landmarks, map frame, metres\nelement vertex " +
                    std::to_string(landmarks.size()) +
                    "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
                    "property uchar green\nproperty uchar blue\nproperty float error\nend_header\n";
  const size_t header_size = out.size();
  out.resize(header_size + landmarks.size() * 19);
  char* p = &out[header_size];
  for (const format::LandmarkRecord& r : landmarks) {
    const float xyz[3] = {static_cast<float>(r.position[0]), static_cast<float>(r.position[1]),
                          static_cast<float>(r.position[2])};
    std::memcpy(p, xyz, 12);
    std::memcpy(p + 12, r.color, 3);
    std::memcpy(p + 15, &r.mean_reprojection_error_px, 4);
    p += 19;
  }
  return WriteFileAtomically(JoinPath(dir, "landmarks.ply"), out);
}

Status ExportColmapText(const PackageReader& reader, const std::string& dir) {
  HELIMAP_ASSIGN_OR_RETURN(colmap::Reconstruction rec, ToColmapReconstruction(reader));
  return colmap::WriteTextModel(rec, dir);
}

Status ExportJson(const PackageReader& reader, const std::string& dir) {
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(dir));
  HELIMAP_ASSIGN_OR_RETURN(json j, PackageSummaryJson(reader));
  json images = json::array();
  for (size_t i = 0; i < reader.num_images(); ++i) {
    HELIMAP_ASSIGN_OR_RETURN(ImageView v, reader.Image(i));
    const format::ImageRecord& r = *v.record;
    json image = {{"image_id", r.image_id},
                  {"name", std::string(v.name)},
                  {"camera_id", r.camera_id},
                  {"cam_from_map_q", json::array({r.cam_from_map_q[0], r.cam_from_map_q[1],
                                                  r.cam_from_map_q[2], r.cam_from_map_q[3]})},
                  {"cam_from_map_t",
                   json::array({r.cam_from_map_t[0], r.cam_from_map_t[1], r.cam_from_map_t[2]})},
                  {"centre_m", Array3(CameraCentre(r.cam_from_map_q, r.cam_from_map_t))},
                  {"keypoints", r.num_keypoints}};
    if (r.flags & 1) image["capture_time_s"] = r.capture_time_s;
    if (r.flags & 2) {
      image["gps_prior"] = {{"lat_deg", r.gps[0]},
                            {"lon_deg", r.gps[1]},
                            {"alt_m", r.gps[2]},
                            {"horizontal_std_m", r.gps[3]},
                            {"vertical_std_m", r.gps[4]}};
    }
    images.push_back(std::move(image));
  }
  j["images"] = images;
  return WriteFileAtomically(JoinPath(dir, "summary.json"), j.dump(2) + "\n");
}

}  // namespace featuredb
}  // namespace helimap
