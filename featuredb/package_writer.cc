#include "featuredb/package_writer.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <ctime>
#include <limits>
#include <random>
#include <set>
#include <unordered_map>
#include <unordered_set>

#include "base/checksum.h"
#include "featuredb/format.h"
#include "featuredb/section_codec.h"

namespace helimap {
namespace featuredb {
namespace {

using format::SectionKind;

bool IsUnitQuaternion(const std::array<double, 4>& q) {
  double n2 = 0;
  for (double v : q) n2 += v * v;
  return std::abs(std::sqrt(n2) - 1.0) < 1e-3;
}

template <size_t N>
bool AllFinite(const std::array<double, N>& values) {
  for (double v : values) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

Status Invalid(const std::string& m) { return Status::InvalidArgument("map package: " + m); }

Status CheckShortName(const std::string& name, const std::string& what) {
  if (name.size() > 23) return Invalid(what + " '" + name + "' is longer than 23 bytes");
  if (name.find('\0') != std::string::npos) return Invalid(what + " contains a NUL byte");
  return Status::Ok();
}

// Where the bytes go: the atomic file, or a string for SerializePackage().
class Sink {
 public:
  virtual ~Sink() = default;
  virtual Status Append(const void* data, size_t size) = 0;
  virtual Status WriteAt(uint64_t offset, const void* data, size_t size) = 0;
  virtual uint64_t size() const = 0;
};

class FileSink : public Sink {
 public:
  explicit FileSink(AtomicFileWriter* writer) : writer_(writer) {}
  Status Append(const void* data, size_t size) override { return writer_->Append(data, size); }
  Status WriteAt(uint64_t offset, const void* data, size_t size) override {
    return writer_->WriteAt(offset, data, size);
  }
  uint64_t size() const override { return writer_->bytes_written(); }

 private:
  AtomicFileWriter* writer_;
};

class StringSink : public Sink {
 public:
  Status Append(const void* data, size_t size) override {
    out_.append(static_cast<const char*>(data), size);
    return Status::Ok();
  }
  Status WriteAt(uint64_t offset, const void* data, size_t size) override {
    std::memcpy(&out_[offset], data, size);
    return Status::Ok();
  }
  uint64_t size() const override { return out_.size(); }
  std::string& bytes() { return out_; }

 private:
  std::string out_;
};

// Streams sections to a Sink, each 64-byte aligned and hashed as it is written, and records the
// section table.
class SectionStream {
 public:
  explicit SectionStream(Sink* sink) : sink_(sink) {}

  Status Begin(SectionKind kind, uint32_t record_size, uint64_t count) {
    HELIMAP_RETURN_IF_ERROR(PadTo(format::kSectionAlign));
    current_ = format::SectionEntry{};
    current_.kind = static_cast<uint32_t>(kind);
    current_.record_size = record_size;
    current_.offset = sink_->size();
    current_.count = count;
    hasher_ = std::make_unique<Xxh3Hasher>();
    return Status::Ok();
  }
  Status Append(const void* data, size_t size) {
    if (size == 0) return Status::Ok();
    hasher_->Update(data, size);
    return sink_->Append(data, size);
  }
  Status Append(const std::string& s) { return Append(s.data(), s.size()); }
  // Pads inside the current section (hashed) so that the next byte is at a multiple of `align`
  // from the section start.
  Status PadInside(uint64_t align) {
    static const uint8_t kZeros[64] = {};
    const uint64_t pos = sink_->size() - current_.offset;
    const uint64_t pad = (align - pos % align) % align;
    return Append(kZeros, pad);
  }
  uint64_t PositionInSection() const { return sink_->size() - current_.offset; }
  void End() {
    current_.size = sink_->size() - current_.offset;
    current_.checksum = hasher_->Digest();
    entries_.push_back(current_);
  }
  // Pads the file (outside any section) to a multiple of `align`.
  Status PadTo(uint64_t align) {
    static const uint8_t kZeros[64] = {};
    const uint64_t pad = (align - sink_->size() % align) % align;
    return pad == 0 ? Status::Ok() : sink_->Append(kZeros, pad);
  }
  const std::vector<format::SectionEntry>& entries() const { return entries_; }

 private:
  Sink* sink_;
  format::SectionEntry current_{};
  std::unique_ptr<Xxh3Hasher> hasher_;
  std::vector<format::SectionEntry> entries_;
};

void SetShortName(const std::string& name, format::ShortName* out) {
  std::memset(out->chars, 0, sizeof(out->chars));
  std::memcpy(out->chars, name.data(), std::min(name.size(), sizeof(out->chars) - 1));
}

Status WriteBlob(SectionStream* stream, const std::vector<uint8_t>& blob, format::BlobRef* ref) {
  *ref = format::BlobRef{};
  ref->checksum = Xxh3_64(blob.data(), blob.size());
  if (blob.empty()) return Status::Ok();
  HELIMAP_RETURN_IF_ERROR(stream->PadInside(64));
  ref->offset = stream->PositionInSection();
  ref->size = blob.size();
  return stream->Append(blob.data(), blob.size());
}

Status WriteAll(const MapPackage& package, const WriteOptions& options, Sink* sink,
                WriteSummary* summary) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_RETURN_IF_ERROR(ValidatePackage(package));

  // Id and time: fixed by the options, kept from the package, or fresh.
  std::string package_id = options.package_id;
  if (package_id.empty()) {
    package_id =
        (!options.fresh_package_id && internal::IsValidPackageId(package.metadata.package_id))
            ? package.metadata.package_id
            : NewPackageId();
  }
  const int64_t creation_time = options.creation_time_unix_s >= 0
                                    ? options.creation_time_unix_s
                                    : static_cast<int64_t>(std::time(nullptr));

  const TileGrid* grid = &package.tile_grid;
  const std::vector<Tile>* tiles = &package.tiles;
  MapPackage single;  // Only its grid and tile are used.
  if (tiles->empty() && options.add_single_tile_if_untiled) {
    // MakeSingleTile() needs landmarks and images; give it a shallow stand-in.
    Tile tile;
    tile.landmark_indices.resize(package.landmarks.size());
    for (size_t i = 0; i < package.landmarks.size(); ++i) {
      tile.landmark_indices[i] = static_cast<uint32_t>(i);
    }
    for (const MapImage& image : package.images) tile.image_ids.push_back(image.image_id);
    MapPackage bounds;
    bounds.landmarks.reserve(package.landmarks.size());
    for (const Landmark& l : package.landmarks) {
      Landmark p;
      p.position = l.position;
      bounds.landmarks.push_back(std::move(p));
    }
    MakeSingleTile(&bounds);
    single.tile_grid = bounds.tile_grid;
    single.tiles.push_back(std::move(tile));
    grid = &single.tile_grid;
    tiles = &single.tiles;
  }

  const size_t row_bytes = package.feature_config.DescriptorBytes();
  uint64_t num_keypoints = 0;
  for (const MapImage& image : package.images) num_keypoints += image.keypoints.size();
  uint64_t num_track = 0;
  for (const Landmark& l : package.landmarks) num_track += l.track.size();

  format::FileHeader header;
  std::memset(&header, 0, sizeof(header));
  HELIMAP_RETURN_IF_ERROR(sink->Append(&header, sizeof(header)));  // Patched at the end.
  SectionStream stream(sink);

  // META.
  internal::MetaSection meta;
  meta.metadata = package.metadata;
  meta.metadata.package_id.clear();
  meta.metadata.creation_time_unix_s = creation_time;
  meta.feature_config = package.feature_config;
  meta.geo_frame = package.geo_frame;
  if (package.landmarks.empty()) {
    meta.extent.min_m = {1, 1, 1};
    meta.extent.max_m = {0, 0, 0};
  } else {
    const double inf = std::numeric_limits<double>::infinity();
    meta.extent.min_m = {inf, inf, inf};
    meta.extent.max_m = {-inf, -inf, -inf};
    for (const Landmark& l : package.landmarks) {
      for (int k = 0; k < 3; ++k) {
        meta.extent.min_m[k] = std::min(meta.extent.min_m[k], l.position[k]);
        meta.extent.max_m[k] = std::max(meta.extent.max_m[k], l.position[k]);
      }
    }
  }
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kMetadata, 0, 1));
  HELIMAP_RETURN_IF_ERROR(stream.Append(internal::EncodeMeta(meta)));
  stream.End();

  // CAMS.
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kCameras, 0, package.cameras.size()));
  HELIMAP_RETURN_IF_ERROR(stream.Append(internal::EncodeCameras(package.cameras)));
  stream.End();

  // IMGS (names go to STRS in the same order).
  HELIMAP_RETURN_IF_ERROR(
      stream.Begin(SectionKind::kImages, sizeof(format::ImageRecord), package.images.size()));
  {
    uint64_t keypoint_begin = 0;
    uint64_t name_offset = 0;
    for (const MapImage& image : package.images) {
      format::ImageRecord r;
      std::memset(&r, 0, sizeof(r));
      r.image_id = image.image_id;
      r.camera_id = image.camera_id;
      for (int k = 0; k < 4; ++k) r.cam_from_map_q[k] = image.cam_from_map_q[k];
      for (int k = 0; k < 3; ++k) r.cam_from_map_t[k] = image.cam_from_map_t[k];
      if (image.capture_time_s) {
        r.flags |= 1;
        r.capture_time_s = *image.capture_time_s;
      }
      if (image.gps_prior) {
        r.flags |= 2;
        const GpsPrior& g = *image.gps_prior;
        r.gps[0] = g.lat_deg;
        r.gps[1] = g.lon_deg;
        r.gps[2] = g.alt_m;
        r.gps[3] = g.horizontal_std_m;
        r.gps[4] = g.vertical_std_m;
      }
      r.keypoint_begin = keypoint_begin;
      r.num_keypoints = static_cast<uint32_t>(image.keypoints.size());
      r.name_offset = name_offset;
      r.name_size = static_cast<uint32_t>(image.name.size());
      keypoint_begin += image.keypoints.size();
      name_offset += image.name.size();
      HELIMAP_RETURN_IF_ERROR(stream.Append(&r, sizeof(r)));
    }
  }
  stream.End();

  // STRS.
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kStrings, 0, package.images.size()));
  for (const MapImage& image : package.images) HELIMAP_RETURN_IF_ERROR(stream.Append(image.name));
  stream.End();

  // KPTS, KDSC.
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kKeypoints, sizeof(Keypoint), num_keypoints));
  for (const MapImage& image : package.images) {
    HELIMAP_RETURN_IF_ERROR(
        stream.Append(image.keypoints.data(), image.keypoints.size() * sizeof(Keypoint)));
  }
  stream.End();
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kKeypointDescriptors,
                                       static_cast<uint32_t>(row_bytes), num_keypoints));
  for (const MapImage& image : package.images) {
    HELIMAP_RETURN_IF_ERROR(stream.Append(image.descriptors.data(), image.descriptors.size()));
  }
  stream.End();

  // LMKS, in chunks to bound the temporary memory.
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kLandmarks, sizeof(format::LandmarkRecord),
                                       package.landmarks.size()));
  {
    std::vector<format::LandmarkRecord> chunk;
    chunk.reserve(4096);
    uint64_t track_begin = 0;
    for (size_t i = 0; i < package.landmarks.size(); ++i) {
      const Landmark& l = package.landmarks[i];
      format::LandmarkRecord r;
      std::memset(&r, 0, sizeof(r));
      r.landmark_id = l.landmark_id;
      for (int k = 0; k < 3; ++k) r.position[k] = l.position[k];
      r.mean_reprojection_error_px = l.mean_reprojection_error_px;
      for (int k = 0; k < 3; ++k) r.color[k] = l.color[k];
      r.track_begin = track_begin;
      r.track_size = static_cast<uint32_t>(l.track.size());
      track_begin += l.track.size();
      chunk.push_back(r);
      if (chunk.size() == 4096 || i + 1 == package.landmarks.size()) {
        HELIMAP_RETURN_IF_ERROR(
            stream.Append(chunk.data(), chunk.size() * sizeof(format::LandmarkRecord)));
        chunk.clear();
      }
    }
  }
  stream.End();

  // TRCK, LDSC.
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kTracks, sizeof(TrackElement), num_track));
  for (const Landmark& l : package.landmarks) {
    HELIMAP_RETURN_IF_ERROR(stream.Append(l.track.data(), l.track.size() * sizeof(TrackElement)));
  }
  stream.End();
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kLandmarkDescriptors,
                                       static_cast<uint32_t>(row_bytes), package.landmarks.size()));
  for (const Landmark& l : package.landmarks) {
    HELIMAP_RETURN_IF_ERROR(stream.Append(l.descriptor.data(), l.descriptor.size()));
  }
  stream.End();

  // TIDX and TBLB first in memory order of the tiles, then TILE referring to them. TILE is
  // written after them so that the records can carry offsets and checksums in one pass.
  std::vector<format::TileRecord> tile_records(tiles->size());
  uint64_t num_indices = 0;
  for (const Tile& t : *tiles) num_indices += t.landmark_indices.size() + t.image_ids.size();
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kTileIndices, 4, num_indices));
  {
    uint64_t at = 0;
    for (size_t i = 0; i < tiles->size(); ++i) {
      const Tile& t = (*tiles)[i];
      format::TileRecord& r = tile_records[i];
      std::memset(&r, 0, sizeof(r));
      r.col = t.col;
      r.row = t.row;
      r.landmark_indices_begin = at;
      r.num_landmark_indices = t.landmark_indices.size();
      at += t.landmark_indices.size();
      r.image_ids_begin = at;
      r.num_image_ids = t.image_ids.size();
      at += t.image_ids.size();
      Xxh3Hasher h;
      h.Update(t.landmark_indices.data(), t.landmark_indices.size() * 4);
      h.Update(t.image_ids.data(), t.image_ids.size() * 4);
      r.indices_checksum = h.Digest();
      HELIMAP_RETURN_IF_ERROR(
          stream.Append(t.landmark_indices.data(), t.landmark_indices.size() * 4));
      HELIMAP_RETURN_IF_ERROR(stream.Append(t.image_ids.data(), t.image_ids.size() * 4));
    }
  }
  stream.End();
  HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kTileBlobs, 0, tiles->size()));
  for (size_t i = 0; i < tiles->size(); ++i) {
    const Tile& t = (*tiles)[i];
    format::TileRecord& r = tile_records[i];
    SetShortName(t.descriptor_encoding, &r.descriptor_encoding);
    SetShortName(t.index_kind, &r.index_kind);
    SetShortName(t.ortho_format, &r.ortho_format);
    HELIMAP_RETURN_IF_ERROR(WriteBlob(&stream, t.codebook, &r.codebook));
    HELIMAP_RETURN_IF_ERROR(WriteBlob(&stream, t.search_descriptors, &r.search_descriptors));
    HELIMAP_RETURN_IF_ERROR(WriteBlob(&stream, t.index_blob, &r.index_blob));
    HELIMAP_RETURN_IF_ERROR(WriteBlob(&stream, t.ortho_patch, &r.ortho_patch));
    for (int k = 0; k < 6; ++k) r.map_from_pixel[k] = t.map_from_pixel[k];
  }
  stream.End();
  HELIMAP_RETURN_IF_ERROR(
      stream.Begin(SectionKind::kTiles, sizeof(format::TileRecord), tiles->size()));
  {
    format::TileGridRecord g;
    std::memset(&g, 0, sizeof(g));
    g.origin_x_m = grid->origin_x_m;
    g.origin_y_m = grid->origin_y_m;
    g.tile_size_x_m = grid->tile_size_x_m;
    g.tile_size_y_m = grid->tile_size_y_m;
    g.num_cols = grid->num_cols;
    g.num_rows = grid->num_rows;
    g.num_tiles = tiles->size();
    HELIMAP_RETURN_IF_ERROR(stream.Append(&g, sizeof(g)));
    HELIMAP_RETURN_IF_ERROR(
        stream.Append(tile_records.data(), tile_records.size() * sizeof(format::TileRecord)));
  }
  stream.End();

  // ELEV.
  if (package.elevation) {
    const ElevationModel& e = *package.elevation;
    HELIMAP_RETURN_IF_ERROR(stream.Begin(SectionKind::kElevation, 4, e.heights_m.size()));
    format::ElevationRecord r;
    std::memset(&r, 0, sizeof(r));
    r.origin_x_m = e.origin_x_m;
    r.origin_y_m = e.origin_y_m;
    r.cell_size_m = e.cell_size_m;
    r.num_cols = e.num_cols;
    r.num_rows = e.num_rows;
    HELIMAP_RETURN_IF_ERROR(stream.Append(&r, sizeof(r)));
    HELIMAP_RETURN_IF_ERROR(stream.Append(e.heights_m.data(), e.heights_m.size() * 4));
    stream.End();
  }

  // Section table, then the header.
  HELIMAP_RETURN_IF_ERROR(stream.PadTo(8));
  const auto& entries = stream.entries();
  const uint64_t table_offset = sink->size();
  const size_t table_bytes = entries.size() * sizeof(format::SectionEntry);
  HELIMAP_RETURN_IF_ERROR(sink->Append(entries.data(), table_bytes));

  std::memcpy(header.magic, format::kMagic, sizeof(header.magic));
  header.version_major = format::kVersionMajor;
  header.version_minor = format::kVersionMinor;
  header.header_size = sizeof(format::FileHeader);
  header.num_sections = static_cast<uint32_t>(entries.size());
  header.section_table_offset = table_offset;
  header.file_size = sink->size();
  header.section_table_checksum = Xxh3_64(entries.data(), table_bytes);
  header.num_images = package.images.size();
  header.num_keypoints = num_keypoints;
  header.num_landmarks = package.landmarks.size();
  header.num_track_elements = num_track;
  header.num_tiles = tiles->size();
  header.descriptor_row_bytes = static_cast<uint32_t>(row_bytes);
  header.flags = (package.geo_frame.has_geo ? 1u : 0u) | (package.elevation ? 2u : 0u);
  internal::PackageIdToBytes(package_id, header.package_id);
  header.header_checksum = Xxh3_64(&header, offsetof(format::FileHeader, header_checksum));
  HELIMAP_RETURN_IF_ERROR(sink->WriteAt(0, &header, sizeof(header)));

  summary->package_id = package_id;
  summary->creation_time_unix_s = creation_time;
  summary->file_size = sink->size();
  return Status::Ok();
}

}  // namespace

Status WriteOptions::Check() const {
  if (!package_id.empty() && !internal::IsValidPackageId(package_id)) {
    return Status::InvalidArgument(
        "WriteOptions.package_id must be 32 lowercase hex digits, got '" + package_id + "'");
  }
  return Status::Ok();
}

std::string NewPackageId() {
  std::random_device rd;
  uint8_t bytes[16];
  for (int i = 0; i < 16; i += 4) {
    const uint32_t v = rd();
    std::memcpy(bytes + i, &v, 4);
  }
  return internal::PackageIdFromBytes(bytes);
}

Status ValidatePackage(const MapPackage& package) {
  if (Status s = package.feature_config.Check(); !s.ok()) return Invalid(s.message());
  if (Status s = package.geo_frame.Check(); !s.ok()) return Invalid(s.message());
  const size_t row_bytes = package.feature_config.DescriptorBytes();

  std::unordered_map<uint32_t, const Camera*> cameras;
  for (const Camera& c : package.cameras) {
    const std::string what = "camera " + std::to_string(c.camera_id);
    if (!cameras.emplace(c.camera_id, &c).second) return Invalid(what + ": duplicate camera id");
    const int n = CameraModelNumParams(c.model);
    if (n == 0) return Invalid(what + ": unknown camera model");
    if (c.params.size() != static_cast<size_t>(n)) {
      return Invalid(what + ": " + std::to_string(c.params.size()) + " parameters, " +
                     CameraModelName(c.model) + " needs " + std::to_string(n));
    }
    for (double p : c.params) {
      if (!std::isfinite(p)) return Invalid(what + ": parameter is not finite");
    }
  }
  if (package.cameras.size() > (uint64_t{1} << 24)) return Invalid("too many cameras");

  std::unordered_set<uint64_t> landmark_ids;
  landmark_ids.reserve(package.landmarks.size());
  for (const Landmark& l : package.landmarks) {
    if (l.landmark_id == kNoLandmark) return Invalid("a landmark has the reserved id kNoLandmark");
    if (!landmark_ids.insert(l.landmark_id).second) {
      return Invalid("landmark " + std::to_string(l.landmark_id) + ": duplicate landmark id");
    }
  }
  if (package.landmarks.size() > std::numeric_limits<uint32_t>::max()) {
    return Invalid("more than 2^32-1 landmarks");
  }

  std::unordered_map<uint32_t, const MapImage*> images;
  for (const MapImage& image : package.images) {
    const std::string what = "image " + std::to_string(image.image_id) + " '" + image.name + "'";
    if (!images.emplace(image.image_id, &image).second)
      return Invalid(what + ": duplicate image id");
    if (cameras.count(image.camera_id) == 0) {
      return Invalid(what + ": unknown camera id " + std::to_string(image.camera_id));
    }
    if (!IsUnitQuaternion(image.cam_from_map_q)) {
      return Invalid(what + ": cam_from_map_q is not a unit quaternion");
    }
    if (!AllFinite(image.cam_from_map_t)) return Invalid(what + ": cam_from_map_t is not finite");
    if (image.keypoints.size() > std::numeric_limits<uint32_t>::max()) {
      return Invalid(what + ": more than 2^32-1 keypoints");
    }
    if (image.name.size() > std::numeric_limits<uint32_t>::max()) {
      return Invalid(what + ": name too long");
    }
    if (image.descriptors.size() != image.keypoints.size() * row_bytes) {
      return Invalid(what + ": " + std::to_string(image.descriptors.size()) +
                     " descriptor bytes, expected " + std::to_string(image.keypoints.size()) +
                     " keypoints x " + std::to_string(row_bytes) + " bytes");
    }
    for (size_t k = 0; k < image.keypoints.size(); ++k) {
      const uint64_t id = image.keypoints[k].landmark_id;
      if (id != kNoLandmark && landmark_ids.count(id) == 0) {
        return Invalid(what + ": keypoint " + std::to_string(k) + " refers to unknown landmark " +
                       std::to_string(id));
      }
    }
  }

  for (const Landmark& l : package.landmarks) {
    const std::string what = "landmark " + std::to_string(l.landmark_id);
    if (!AllFinite(l.position)) return Invalid(what + ": position is not finite");
    if (l.descriptor.size() != row_bytes) {
      return Invalid(what + ": descriptor has " + std::to_string(l.descriptor.size()) +
                     " bytes, expected " + std::to_string(row_bytes));
    }
    if (l.track.size() > std::numeric_limits<uint32_t>::max())
      return Invalid(what + ": track too long");
    for (const TrackElement& e : l.track) {
      auto it = images.find(e.image_id);
      if (it == images.end()) {
        return Invalid(what + ": track refers to unknown image " + std::to_string(e.image_id));
      }
      if (e.keypoint_index >= it->second->keypoints.size()) {
        return Invalid(what + ": track refers to keypoint " + std::to_string(e.keypoint_index) +
                       " of image " + std::to_string(e.image_id) + " which has " +
                       std::to_string(it->second->keypoints.size()));
      }
      if (it->second->keypoints[e.keypoint_index].landmark_id != l.landmark_id) {
        return Invalid(what + ": track element (image " + std::to_string(e.image_id) +
                       ", keypoint " + std::to_string(e.keypoint_index) +
                       ") belongs to another landmark");
      }
    }
  }

  const TileGrid& g = package.tile_grid;
  if (!package.tiles.empty()) {
    if (!(g.tile_size_x_m > 0) || !(g.tile_size_y_m > 0) || !std::isfinite(g.tile_size_x_m) ||
        !std::isfinite(g.tile_size_y_m) || !std::isfinite(g.origin_x_m) ||
        !std::isfinite(g.origin_y_m)) {
      return Invalid("tile grid: sizes must be positive and finite");
    }
  }
  std::set<std::pair<uint32_t, uint32_t>> cells;
  for (size_t i = 0; i < package.tiles.size(); ++i) {
    const Tile& t = package.tiles[i];
    const std::string what = "tile " + std::to_string(i) + " (" + std::to_string(t.col) + ", " +
                             std::to_string(t.row) + ")";
    if (t.col >= g.num_cols || t.row >= g.num_rows) return Invalid(what + ": outside the grid");
    if (!cells.emplace(t.col, t.row).second) return Invalid(what + ": duplicate grid cell");
    for (uint32_t index : t.landmark_indices) {
      if (index >= package.landmarks.size()) {
        return Invalid(what + ": landmark index " + std::to_string(index) + " out of range");
      }
    }
    for (uint32_t id : t.image_ids) {
      if (images.count(id) == 0) return Invalid(what + ": unknown image id " + std::to_string(id));
    }
    HELIMAP_RETURN_IF_ERROR(CheckShortName(t.descriptor_encoding, what + " descriptor_encoding"));
    HELIMAP_RETURN_IF_ERROR(CheckShortName(t.index_kind, what + " index_kind"));
    HELIMAP_RETURN_IF_ERROR(CheckShortName(t.ortho_format, what + " ortho_format"));
    if (!AllFinite(t.map_from_pixel)) return Invalid(what + ": map_from_pixel is not finite");
  }

  if (package.elevation) {
    const ElevationModel& e = *package.elevation;
    if (!(e.cell_size_m > 0) || !std::isfinite(e.cell_size_m) || !std::isfinite(e.origin_x_m) ||
        !std::isfinite(e.origin_y_m)) {
      return Invalid("elevation: cell_size_m must be positive, origin finite");
    }
    if (e.heights_m.size() != uint64_t{e.num_cols} * e.num_rows) {
      return Invalid("elevation: " + std::to_string(e.heights_m.size()) + " heights for a " +
                     std::to_string(e.num_cols) + " x " + std::to_string(e.num_rows) + " grid");
    }
  }
  return Status::Ok();
}

Expected<WriteSummary> WritePackage(const MapPackage& package, const std::string& path,
                                    const WriteOptions& options) {
  AtomicFileWriter writer;
  if (options.fault_injector) writer.set_fault_injector(options.fault_injector);
  HELIMAP_RETURN_IF_ERROR(writer.Open(path));
  FileSink sink(&writer);
  WriteSummary summary;
  if (Status s = WriteAll(package, options, &sink, &summary); !s.ok()) {
    writer.Abort();
    return s.WithContext("writing " + path);
  }
  HELIMAP_RETURN_IF_ERROR(writer.Commit());
  return summary;
}

Expected<std::string> SerializePackage(const MapPackage& package, const WriteOptions& options) {
  StringSink sink;
  WriteSummary summary;
  HELIMAP_RETURN_IF_ERROR(WriteAll(package, options, &sink, &summary));
  return std::move(sink.bytes());
}

}  // namespace featuredb
}  // namespace helimap
