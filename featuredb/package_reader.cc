#include "featuredb/package_reader.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <mutex>
#include <unordered_map>
#include <unordered_set>

#include "base/checksum.h"
#include "base/file_util.h"
#include "featuredb/package_writer.h"
#include "featuredb/section_codec.h"

namespace helimap {
namespace featuredb {
namespace {

using format::SectionKind;

// The known kinds, in the order the writer emits them; `required` ones must be present.
struct KnownKind {
  SectionKind kind;
  bool required;
};
constexpr KnownKind kKnownKinds[] = {
    {SectionKind::kMetadata, true},
    {SectionKind::kCameras, true},
    {SectionKind::kImages, true},
    {SectionKind::kStrings, true},
    {SectionKind::kKeypoints, true},
    {SectionKind::kKeypointDescriptors, true},
    {SectionKind::kLandmarks, true},
    {SectionKind::kTracks, true},
    {SectionKind::kLandmarkDescriptors, true},
    {SectionKind::kTileIndices, true},
    {SectionKind::kTileBlobs, true},
    {SectionKind::kTiles, true},
    {SectionKind::kElevation, false},
};
constexpr int kNumKnownKinds = sizeof(kKnownKinds) / sizeof(kKnownKinds[0]);

int KindSlot(uint32_t kind) {
  for (int i = 0; i < kNumKnownKinds; ++i) {
    if (static_cast<uint32_t>(kKnownKinds[i].kind) == kind) return i;
  }
  return -1;
}

std::string FourCcString(uint32_t kind) {
  std::string s(4, '?');
  for (int i = 0; i < 4; ++i) {
    const char c = static_cast<char>((kind >> (8 * i)) & 0xff);
    s[i] = (c >= 32 && c < 127) ? c : '?';
  }
  return s;
}

// a*b without overflow; false when it would overflow.
bool MulOk(uint64_t a, uint64_t b, uint64_t* out) {
  if (a != 0 && b > UINT64_MAX / a) return false;
  *out = a * b;
  return true;
}

}  // namespace

const char* format::SectionKindName(SectionKind kind) {
  switch (kind) {
    case SectionKind::kMetadata:
      return "META";
    case SectionKind::kCameras:
      return "CAMS";
    case SectionKind::kImages:
      return "IMGS";
    case SectionKind::kStrings:
      return "STRS";
    case SectionKind::kKeypoints:
      return "KPTS";
    case SectionKind::kKeypointDescriptors:
      return "KDSC";
    case SectionKind::kLandmarks:
      return "LMKS";
    case SectionKind::kTracks:
      return "TRCK";
    case SectionKind::kLandmarkDescriptors:
      return "LDSC";
    case SectionKind::kTiles:
      return "TILE";
    case SectionKind::kTileIndices:
      return "TIDX";
    case SectionKind::kTileBlobs:
      return "TBLB";
    case SectionKind::kElevation:
      return "ELEV";
  }
  return "????";
}

struct PackageReader::Impl {
  // The bytes: either a mapping or an owned buffer.
  MappedFile file;
  std::string buffer;
  const uint8_t* data = nullptr;
  uint64_t size = 0;
  std::string path;
  Options options;

  format::FileHeader header{};
  std::vector<format::SectionEntry> entries;
  int slot_entry[kNumKnownKinds];  // Index into `entries` per known kind, -1 when absent.

  PackageMetadata metadata;
  FeatureConfig feature_config;
  GeoFrame geo_frame;
  std::vector<Camera> cameras;
  TileGrid tile_grid;
  Extent extent;
  uint64_t row_bytes = 0;

  // Lazy checksum state per entry: 0 = not checked, 1 = good, 2 = bad. Tiles likewise.
  mutable std::mutex mutex;
  mutable std::vector<uint8_t> section_state;
  mutable std::vector<uint8_t> tile_state;

  std::string What(SectionKind kind) const {
    return path + ": section " + format::SectionKindName(kind);
  }
  Status Corrupt(SectionKind kind, const std::string& problem) const {
    return Status::Corruption(What(kind) + ": " + problem);
  }
  const format::SectionEntry* Entry(SectionKind kind) const {
    const int slot = KindSlot(static_cast<uint32_t>(kind));
    if (slot < 0 || slot_entry[slot] < 0) return nullptr;
    return &entries[slot_entry[slot]];
  }
  const uint8_t* SectionData(SectionKind kind) const { return data + Entry(kind)->offset; }

  Status VerifyEntryChecksum(size_t index) const {
    const format::SectionEntry& e = entries[index];
    {
      std::lock_guard<std::mutex> lock(mutex);
      if (section_state[index] == 1) return Status::Ok();
    }
    // Hash outside the lock: concurrent first touches may both hash, which is harmless.
    const bool good = Xxh3_64(data + e.offset, e.size) == e.checksum;
    {
      std::lock_guard<std::mutex> lock(mutex);
      section_state[index] = good ? 1 : 2;
    }
    if (!good) {
      return Status::Corruption(path + ": section " + FourCcString(e.kind) +
                                ": checksum mismatch (the file is damaged; rebuild or re-copy it)");
    }
    return Status::Ok();
  }
  // Verifies the section's checksum on first touch when the options ask for it.
  Status Touch(SectionKind kind) const {
    if (!options.verify_checksums) return Status::Ok();
    const int slot = KindSlot(static_cast<uint32_t>(kind));
    return VerifyEntryChecksum(static_cast<size_t>(slot_entry[slot]));
  }

  Status Init();
  Status ValidateTable();
  Status TileRecordAt(size_t index, const format::TileRecord** record) const;
  Status CheckTileStructure(size_t index, const format::TileRecord& r) const;
  Status VerifyTileChecksums(size_t index, const format::TileRecord& r) const;
  Span<uint8_t> Blob(const format::BlobRef& ref) const {
    const uint8_t* base = SectionData(SectionKind::kTileBlobs);
    return Span<uint8_t>(ref.size ? base + ref.offset : nullptr, ref.size);
  }
};

Status PackageReader::Impl::Init() {
  if (size < sizeof(format::FileHeader)) {
    return Status::Corruption(path + ": file header: file is " + std::to_string(size) +
                              " bytes, shorter than the 128-byte header (not a .hmap package?)");
  }
  std::memcpy(&header, data, sizeof(header));
  if (std::memcmp(header.magic, format::kMagic, sizeof(header.magic)) != 0) {
    return Status::Corruption(path + ": file header: bad magic (not a .hmap map package)");
  }
  if (Xxh3_64(data, offsetof(format::FileHeader, header_checksum)) != header.header_checksum) {
    return Status::Corruption(path + ": file header: checksum mismatch");
  }
  if (header.version_major != format::kVersionMajor) {
    return Status::Unsupported(path + ": format version " + std::to_string(header.version_major) +
                               "." + std::to_string(header.version_minor) +
                               " is not supported by this reader (major " +
                               std::to_string(format::kVersionMajor) + ")");
  }
  if (header.header_size != sizeof(format::FileHeader)) {
    return Status::Corruption(path + ": file header: header_size " +
                              std::to_string(header.header_size) + " != 128");
  }
  if (header.file_size != size) {
    return Status::Corruption(path + ": file header: file is " + std::to_string(size) +
                              " bytes, header says " + std::to_string(header.file_size) +
                              " (truncated or appended to)");
  }
  if (header.num_sections > format::kMaxSections) {
    return Status::Corruption(path + ": file header: " + std::to_string(header.num_sections) +
                              " sections exceed the limit of " +
                              std::to_string(format::kMaxSections));
  }
  const uint64_t table_bytes = uint64_t{header.num_sections} * sizeof(format::SectionEntry);
  if (header.section_table_offset % 8 != 0 ||
      header.section_table_offset < sizeof(format::FileHeader) ||
      header.section_table_offset > size || table_bytes > size - header.section_table_offset) {
    return Status::Corruption(path + ": section table: offset " +
                              std::to_string(header.section_table_offset) + " and " +
                              std::to_string(header.num_sections) + " entries do not fit the file");
  }
  if (header.section_table_offset + table_bytes != size) {
    return Status::Corruption(path + ": section table: does not end at the end of the file");
  }
  if (Xxh3_64(data + header.section_table_offset, table_bytes) != header.section_table_checksum) {
    return Status::Corruption(path + ": section table: checksum mismatch");
  }
  entries.resize(header.num_sections);
  if (table_bytes > 0) std::memcpy(entries.data(), data + header.section_table_offset, table_bytes);
  section_state.assign(entries.size(), 0);
  HELIMAP_RETURN_IF_ERROR(ValidateTable());

  // The small sections, decoded now (always checksummed: they are tiny and everything relies on
  // them).
  for (SectionKind kind : {SectionKind::kMetadata, SectionKind::kCameras, SectionKind::kTiles}) {
    HELIMAP_RETURN_IF_ERROR(VerifyEntryChecksum(slot_entry[KindSlot(static_cast<uint32_t>(kind))]));
  }
  internal::MetaSection meta;
  const format::SectionEntry* me = Entry(SectionKind::kMetadata);
  HELIMAP_RETURN_IF_ERROR(
      internal::DecodeMeta(data + me->offset, me->size, What(SectionKind::kMetadata), &meta));
  metadata = std::move(meta.metadata);
  metadata.package_id = internal::PackageIdFromBytes(header.package_id);
  feature_config = std::move(meta.feature_config);
  geo_frame = meta.geo_frame;
  extent = meta.extent;
  if (geo_frame.has_geo != ((header.flags & 1) != 0)) {
    return Corrupt(SectionKind::kMetadata, "geo frame disagrees with the header flags");
  }
  if (feature_config.DescriptorBytes() != header.descriptor_row_bytes) {
    return Corrupt(SectionKind::kMetadata, "feature configuration's descriptor size " +
                                               std::to_string(feature_config.DescriptorBytes()) +
                                               " disagrees with the header's " +
                                               std::to_string(header.descriptor_row_bytes));
  }
  const format::SectionEntry* ce = Entry(SectionKind::kCameras);
  HELIMAP_RETURN_IF_ERROR(internal::DecodeCameras(data + ce->offset, ce->size, ce->count,
                                                  What(SectionKind::kCameras), &cameras));
  format::TileGridRecord g;
  std::memcpy(&g, SectionData(SectionKind::kTiles), sizeof(g));
  if (g.num_tiles != header.num_tiles) {
    return Corrupt(SectionKind::kTiles, "grid says " + std::to_string(g.num_tiles) +
                                            " tiles, header " + std::to_string(header.num_tiles));
  }
  tile_grid.origin_x_m = g.origin_x_m;
  tile_grid.origin_y_m = g.origin_y_m;
  tile_grid.tile_size_x_m = g.tile_size_x_m;
  tile_grid.tile_size_y_m = g.tile_size_y_m;
  tile_grid.num_cols = g.num_cols;
  tile_grid.num_rows = g.num_rows;
  tile_state.assign(header.num_tiles, 0);
  return Status::Ok();
}

Status PackageReader::Impl::ValidateTable() {
  for (int& s : slot_entry) s = -1;
  const uint64_t body_end = header.section_table_offset;
  std::vector<std::pair<uint64_t, uint64_t>> ranges;
  for (size_t i = 0; i < entries.size(); ++i) {
    const format::SectionEntry& e = entries[i];
    const std::string name = path + ": section " + FourCcString(e.kind);
    if (e.offset % format::kSectionAlign != 0) {
      return Status::Corruption(name + ": offset " + std::to_string(e.offset) +
                                " is not 64-byte aligned");
    }
    if (e.offset < sizeof(format::FileHeader) || e.offset > body_end ||
        e.size > body_end - e.offset) {
      return Status::Corruption(name + ": offset " + std::to_string(e.offset) + " + size " +
                                std::to_string(e.size) + " lies outside the file body (" +
                                std::to_string(body_end) + " bytes)");
    }
    ranges.emplace_back(e.offset, e.offset + e.size);
    const int slot = KindSlot(e.kind);
    if (slot < 0) continue;  // An unknown (newer minor) section: bounds-checked, else ignored.
    if (slot_entry[slot] >= 0) return Status::Corruption(name + ": appears twice");
    slot_entry[slot] = static_cast<int>(i);
  }
  std::sort(ranges.begin(), ranges.end());
  for (size_t i = 1; i < ranges.size(); ++i) {
    if (ranges[i].first < ranges[i - 1].second) {
      return Status::Corruption(path + ": section table: sections overlap at byte " +
                                std::to_string(ranges[i].first));
    }
  }
  for (int k = 0; k < kNumKnownKinds; ++k) {
    if (kKnownKinds[k].required && slot_entry[k] < 0) {
      return Status::Corruption(path + ": section " + format::SectionKindName(kKnownKinds[k].kind) +
                                ": missing");
    }
  }
  const bool has_elevation = (header.flags & 2) != 0;
  if (has_elevation != (Entry(SectionKind::kElevation) != nullptr)) {
    return Corrupt(SectionKind::kElevation, "presence disagrees with the header flags");
  }

  // Array sections: record size, count and byte size must agree with each other and the header.
  auto check_array = [&](SectionKind kind, uint64_t record_size, uint64_t count) -> Status {
    const format::SectionEntry& e = *Entry(kind);
    uint64_t bytes = 0;
    if (e.record_size != record_size) {
      return Corrupt(kind, "record size " + std::to_string(e.record_size) + ", expected " +
                               std::to_string(record_size));
    }
    if (e.count != count) {
      return Corrupt(kind, "count " + std::to_string(e.count) + " disagrees with the header's " +
                               std::to_string(count));
    }
    if (!MulOk(count, record_size, &bytes) || bytes != e.size) {
      return Corrupt(kind, "size " + std::to_string(e.size) + " != " + std::to_string(count) +
                               " records x " + std::to_string(record_size) + " bytes");
    }
    return Status::Ok();
  };
  row_bytes = header.descriptor_row_bytes;
  HELIMAP_RETURN_IF_ERROR(
      check_array(SectionKind::kImages, sizeof(format::ImageRecord), header.num_images));
  HELIMAP_RETURN_IF_ERROR(
      check_array(SectionKind::kKeypoints, sizeof(Keypoint), header.num_keypoints));
  HELIMAP_RETURN_IF_ERROR(
      check_array(SectionKind::kKeypointDescriptors, row_bytes, header.num_keypoints));
  HELIMAP_RETURN_IF_ERROR(
      check_array(SectionKind::kLandmarks, sizeof(format::LandmarkRecord), header.num_landmarks));
  HELIMAP_RETURN_IF_ERROR(
      check_array(SectionKind::kTracks, sizeof(TrackElement), header.num_track_elements));
  HELIMAP_RETURN_IF_ERROR(
      check_array(SectionKind::kLandmarkDescriptors, row_bytes, header.num_landmarks));
  const format::SectionEntry& ti = *Entry(SectionKind::kTileIndices);
  HELIMAP_RETURN_IF_ERROR(check_array(SectionKind::kTileIndices, 4, ti.count));
  if (Entry(SectionKind::kTileBlobs)->count != header.num_tiles) {
    return Corrupt(SectionKind::kTileBlobs, "count disagrees with the header's tile count");
  }
  // TILE: a grid record then num_tiles tile records.
  const format::SectionEntry& te = *Entry(SectionKind::kTiles);
  uint64_t tile_bytes = 0;
  if (te.record_size != sizeof(format::TileRecord) || te.count != header.num_tiles ||
      !MulOk(header.num_tiles, sizeof(format::TileRecord), &tile_bytes) ||
      tile_bytes > UINT64_MAX - sizeof(format::TileGridRecord) ||
      te.size != sizeof(format::TileGridRecord) + tile_bytes) {
    return Corrupt(SectionKind::kTiles, "size " + std::to_string(te.size) + " does not hold " +
                                            std::to_string(header.num_tiles) + " tiles");
  }
  if (const format::SectionEntry* ee = Entry(SectionKind::kElevation)) {
    uint64_t bytes = 0;
    if (ee->size < sizeof(format::ElevationRecord) || ee->record_size != 4 ||
        !MulOk(ee->count, 4, &bytes) || ee->size - sizeof(format::ElevationRecord) != bytes) {
      return Corrupt(SectionKind::kElevation, "size " + std::to_string(ee->size) +
                                                  " does not hold " + std::to_string(ee->count) +
                                                  " heights");
    }
  }
  // Tracks reference keypoints by uint32 index and tiles reference landmarks likewise.
  if (header.num_landmarks > UINT32_MAX) {
    return Corrupt(SectionKind::kLandmarks, "more than 2^32-1 landmarks");
  }
  return Status::Ok();
}

Status PackageReader::Impl::TileRecordAt(size_t index, const format::TileRecord** record) const {
  if (index >= header.num_tiles) {
    return Status::NotFound(path + ": tile " + std::to_string(index) + " does not exist (" +
                            std::to_string(header.num_tiles) + " tiles)");
  }
  *record = reinterpret_cast<const format::TileRecord*>(SectionData(SectionKind::kTiles) +
                                                        sizeof(format::TileGridRecord)) +
            index;
  return Status::Ok();
}

Status PackageReader::Impl::CheckTileStructure(size_t index, const format::TileRecord& r) const {
  const std::string t = "tile " + std::to_string(index) + ": ";
  if (r.col >= tile_grid.num_cols || r.row >= tile_grid.num_rows) {
    return Corrupt(SectionKind::kTiles, t + "cell outside the grid");
  }
  const uint64_t n = Entry(SectionKind::kTileIndices)->count;
  if (r.landmark_indices_begin > n || r.num_landmark_indices > n - r.landmark_indices_begin ||
      r.image_ids_begin > n || r.num_image_ids > n - r.image_ids_begin) {
    return Corrupt(SectionKind::kTiles, t + "index ranges exceed section TIDX");
  }
  const uint64_t blob_bytes = Entry(SectionKind::kTileBlobs)->size;
  for (const format::BlobRef* ref :
       {&r.codebook, &r.search_descriptors, &r.index_blob, &r.ortho_patch}) {
    if (ref->size == 0) continue;
    if (ref->offset % 64 != 0 || ref->offset > blob_bytes || ref->size > blob_bytes - ref->offset) {
      return Corrupt(SectionKind::kTiles, t + "blob range exceeds section TBLB");
    }
  }
  for (const format::ShortName* name : {&r.descriptor_encoding, &r.index_kind, &r.ortho_format}) {
    if (std::memchr(name->chars, '\0', sizeof(name->chars)) == nullptr) {
      return Corrupt(SectionKind::kTiles, t + "name not NUL-terminated");
    }
  }
  return Status::Ok();
}

Status PackageReader::Impl::VerifyTileChecksums(size_t index, const format::TileRecord& r) const {
  {
    std::lock_guard<std::mutex> lock(mutex);
    if (tile_state[index] == 1) return Status::Ok();
  }
  const auto* indices = reinterpret_cast<const uint32_t*>(SectionData(SectionKind::kTileIndices));
  Xxh3Hasher h;
  h.Update(indices + r.landmark_indices_begin, r.num_landmark_indices * 4);
  h.Update(indices + r.image_ids_begin, r.num_image_ids * 4);
  bool good = h.Digest() == r.indices_checksum;
  const char* bad = "index lists";
  for (const auto& [ref, name] :
       {std::pair{&r.codebook, "codebook"}, std::pair{&r.search_descriptors, "search descriptors"},
        std::pair{&r.index_blob, "index blob"}, std::pair{&r.ortho_patch, "ortho patch"}}) {
    if (!good) break;
    const Span<uint8_t> blob = Blob(*ref);
    if (Xxh3_64(blob.data(), blob.size()) != ref->checksum) {
      good = false;
      bad = name;
    }
  }
  {
    std::lock_guard<std::mutex> lock(mutex);
    tile_state[index] = good ? 1 : 2;
  }
  if (!good) {
    return Corrupt(SectionKind::kTileBlobs,
                   "tile " + std::to_string(index) + ": " + bad + " checksum mismatch");
  }
  return Status::Ok();
}

PackageReader::PackageReader() = default;
PackageReader::~PackageReader() = default;
PackageReader::PackageReader(PackageReader&&) noexcept = default;
PackageReader& PackageReader::operator=(PackageReader&&) noexcept = default;

Expected<PackageReader> PackageReader::Open(const std::string& path, const Options& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_ASSIGN_OR_RETURN(MappedFile file, MappedFile::Open(path));
  PackageReader reader;
  reader.impl_ = std::make_unique<Impl>();
  Impl& impl = *reader.impl_;
  impl.file = std::move(file);
  impl.data = impl.file.data();
  impl.size = impl.file.size();
  impl.path = path;
  impl.options = options;
  HELIMAP_RETURN_IF_ERROR(impl.Init());
  return reader;
}

Expected<PackageReader> PackageReader::OpenBuffer(std::string bytes, const std::string& name,
                                                  const Options& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  PackageReader reader;
  reader.impl_ = std::make_unique<Impl>();
  Impl& impl = *reader.impl_;
  impl.buffer = std::move(bytes);
  impl.data = reinterpret_cast<const uint8_t*>(impl.buffer.data());
  impl.size = impl.buffer.size();
  impl.path = name;
  impl.options = options;
  HELIMAP_RETURN_IF_ERROR(impl.Init());
  return reader;
}

const std::string& PackageReader::path() const { return impl_->path; }
uint32_t PackageReader::version_major() const { return impl_->header.version_major; }
uint32_t PackageReader::version_minor() const { return impl_->header.version_minor; }
uint64_t PackageReader::file_size() const { return impl_->size; }

std::vector<SectionInfo> PackageReader::sections() const {
  std::vector<SectionInfo> out;
  for (const format::SectionEntry& e : impl_->entries) {
    SectionInfo info;
    info.name = FourCcString(e.kind);
    info.offset = e.offset;
    info.size = e.size;
    info.count = e.count;
    info.record_size = e.record_size;
    info.checksum = e.checksum;
    out.push_back(info);
  }
  return out;
}

const PackageMetadata& PackageReader::metadata() const { return impl_->metadata; }
const FeatureConfig& PackageReader::feature_config() const { return impl_->feature_config; }
const GeoFrame& PackageReader::geo_frame() const { return impl_->geo_frame; }
const std::vector<Camera>& PackageReader::cameras() const { return impl_->cameras; }
const TileGrid& PackageReader::tile_grid() const { return impl_->tile_grid; }
const Extent& PackageReader::extent() const { return impl_->extent; }
bool PackageReader::has_elevation() const { return (impl_->header.flags & 2) != 0; }
size_t PackageReader::num_images() const { return impl_->header.num_images; }
size_t PackageReader::num_keypoints() const { return impl_->header.num_keypoints; }
size_t PackageReader::num_landmarks() const { return impl_->header.num_landmarks; }
size_t PackageReader::num_track_elements() const { return impl_->header.num_track_elements; }
size_t PackageReader::num_tiles() const { return impl_->header.num_tiles; }

Expected<ImageView> PackageReader::Image(size_t index) const {
  const Impl& m = *impl_;
  if (index >= m.header.num_images) {
    return Status::NotFound(m.path + ": image index " + std::to_string(index) +
                            " does not exist (" + std::to_string(m.header.num_images) + " images)");
  }
  for (SectionKind kind : {SectionKind::kImages, SectionKind::kStrings, SectionKind::kKeypoints,
                           SectionKind::kKeypointDescriptors}) {
    HELIMAP_RETURN_IF_ERROR(m.Touch(kind));
  }
  ImageView view;
  view.record =
      reinterpret_cast<const format::ImageRecord*>(m.SectionData(SectionKind::kImages)) + index;
  const format::ImageRecord& r = *view.record;
  const std::string what = "image " + std::to_string(index) + ": ";
  const uint64_t strs = m.Entry(SectionKind::kStrings)->size;
  if (r.name_offset > strs || r.name_size > strs - r.name_offset) {
    return m.Corrupt(SectionKind::kImages, what + "name range exceeds section STRS");
  }
  if (r.keypoint_begin > m.header.num_keypoints ||
      r.num_keypoints > m.header.num_keypoints - r.keypoint_begin) {
    return m.Corrupt(SectionKind::kImages, what + "keypoint range exceeds section KPTS");
  }
  view.name = std::string_view(
      reinterpret_cast<const char*>(m.SectionData(SectionKind::kStrings)) + r.name_offset,
      r.name_size);
  view.keypoints = Span<Keypoint>(
      reinterpret_cast<const Keypoint*>(m.SectionData(SectionKind::kKeypoints)) + r.keypoint_begin,
      r.num_keypoints);
  view.descriptors.data =
      m.SectionData(SectionKind::kKeypointDescriptors) + r.keypoint_begin * m.row_bytes;
  view.descriptors.rows = r.num_keypoints;
  view.descriptors.row_bytes = m.row_bytes;
  return view;
}

Expected<Span<format::LandmarkRecord>> PackageReader::Landmarks() const {
  const Impl& m = *impl_;
  HELIMAP_RETURN_IF_ERROR(m.Touch(SectionKind::kLandmarks));
  return Span<format::LandmarkRecord>(
      reinterpret_cast<const format::LandmarkRecord*>(m.SectionData(SectionKind::kLandmarks)),
      m.header.num_landmarks);
}

Expected<DescriptorRows> PackageReader::LandmarkDescriptors() const {
  const Impl& m = *impl_;
  HELIMAP_RETURN_IF_ERROR(m.Touch(SectionKind::kLandmarkDescriptors));
  DescriptorRows rows;
  rows.data = m.SectionData(SectionKind::kLandmarkDescriptors);
  rows.rows = m.header.num_landmarks;
  rows.row_bytes = m.row_bytes;
  return rows;
}

Expected<Span<TrackElement>> PackageReader::LandmarkTrack(size_t index) const {
  const Impl& m = *impl_;
  if (index >= m.header.num_landmarks) {
    return Status::NotFound(m.path + ": landmark index " + std::to_string(index) +
                            " does not exist");
  }
  HELIMAP_RETURN_IF_ERROR(m.Touch(SectionKind::kLandmarks));
  HELIMAP_RETURN_IF_ERROR(m.Touch(SectionKind::kTracks));
  const auto& r = reinterpret_cast<const format::LandmarkRecord*>(
      m.SectionData(SectionKind::kLandmarks))[index];
  const uint64_t n = m.header.num_track_elements;
  if (r.track_begin > n || r.track_size > n - r.track_begin) {
    return m.Corrupt(SectionKind::kLandmarks,
                     "landmark " + std::to_string(index) + ": track range exceeds section TRCK");
  }
  return Span<TrackElement>(
      reinterpret_cast<const TrackElement*>(m.SectionData(SectionKind::kTracks)) + r.track_begin,
      r.track_size);
}

Expected<TileView> PackageReader::Tile(size_t index) const {
  const Impl& m = *impl_;
  const format::TileRecord* rp = nullptr;
  HELIMAP_RETURN_IF_ERROR(m.TileRecordAt(index, &rp));
  const format::TileRecord& r = *rp;
  HELIMAP_RETURN_IF_ERROR(m.CheckTileStructure(index, r));
  if (m.options.verify_checksums) HELIMAP_RETURN_IF_ERROR(m.VerifyTileChecksums(index, r));
  const auto* indices = reinterpret_cast<const uint32_t*>(m.SectionData(SectionKind::kTileIndices));
  TileView view;
  view.col = r.col;
  view.row = r.row;
  view.landmark_indices =
      Span<uint32_t>(indices + r.landmark_indices_begin, r.num_landmark_indices);
  view.image_ids = Span<uint32_t>(indices + r.image_ids_begin, r.num_image_ids);
  for (uint32_t i : view.landmark_indices) {
    if (i >= m.header.num_landmarks) {
      return m.Corrupt(SectionKind::kTileIndices, "tile " + std::to_string(index) +
                                                      ": landmark index " + std::to_string(i) +
                                                      " out of range");
    }
  }
  auto name_view = [](const format::ShortName& n) {
    return std::string_view(n.chars, std::strlen(n.chars));  // NUL checked above.
  };
  view.descriptor_encoding = name_view(r.descriptor_encoding);
  view.index_kind = name_view(r.index_kind);
  view.ortho_format = name_view(r.ortho_format);
  view.codebook = m.Blob(r.codebook);
  view.search_descriptors = m.Blob(r.search_descriptors);
  view.index_blob = m.Blob(r.index_blob);
  view.ortho_patch = m.Blob(r.ortho_patch);
  for (int k = 0; k < 6; ++k) view.map_from_pixel[k] = r.map_from_pixel[k];
  return view;
}

Expected<ElevationModel> PackageReader::Elevation() const {
  const Impl& m = *impl_;
  const format::SectionEntry* e = m.Entry(SectionKind::kElevation);
  if (e == nullptr) return Status::NotFound(m.path + ": the package has no elevation model");
  HELIMAP_RETURN_IF_ERROR(m.Touch(SectionKind::kElevation));
  format::ElevationRecord r;
  std::memcpy(&r, m.data + e->offset, sizeof(r));
  if (uint64_t{r.num_cols} * r.num_rows != e->count) {
    return m.Corrupt(SectionKind::kElevation, "grid " + std::to_string(r.num_cols) + " x " +
                                                  std::to_string(r.num_rows) + " does not match " +
                                                  std::to_string(e->count) + " heights");
  }
  if (!(r.cell_size_m > 0)) return m.Corrupt(SectionKind::kElevation, "cell size is not positive");
  ElevationModel model;
  model.origin_x_m = r.origin_x_m;
  model.origin_y_m = r.origin_y_m;
  model.cell_size_m = r.cell_size_m;
  model.num_cols = r.num_cols;
  model.num_rows = r.num_rows;
  model.heights_m.resize(e->count);
  if (e->count > 0) {
    std::memcpy(model.heights_m.data(), m.data + e->offset + sizeof(r), e->count * 4);
  }
  return model;
}

Expected<MapPackage> PackageReader::ReadAll() const {
  const Impl& m = *impl_;
  MapPackage out;
  out.metadata = m.metadata;
  out.feature_config = m.feature_config;
  out.geo_frame = m.geo_frame;
  out.cameras = m.cameras;
  out.tile_grid = m.tile_grid;

  out.images.reserve(m.header.num_images);
  for (size_t i = 0; i < m.header.num_images; ++i) {
    HELIMAP_ASSIGN_OR_RETURN(ImageView v, Image(i));
    MapImage image;
    const format::ImageRecord& r = *v.record;
    image.image_id = r.image_id;
    image.name = std::string(v.name);
    image.camera_id = r.camera_id;
    for (int k = 0; k < 4; ++k) image.cam_from_map_q[k] = r.cam_from_map_q[k];
    for (int k = 0; k < 3; ++k) image.cam_from_map_t[k] = r.cam_from_map_t[k];
    if (r.flags & 1) image.capture_time_s = r.capture_time_s;
    if (r.flags & 2) {
      image.gps_prior = GpsPrior{r.gps[0], r.gps[1], r.gps[2], r.gps[3], r.gps[4]};
    }
    image.keypoints.assign(v.keypoints.begin(), v.keypoints.end());
    image.descriptors.assign(v.descriptors.data,
                             v.descriptors.data + v.descriptors.rows * v.descriptors.row_bytes);
    out.images.push_back(std::move(image));
  }

  HELIMAP_ASSIGN_OR_RETURN(Span<format::LandmarkRecord> records, Landmarks());
  HELIMAP_ASSIGN_OR_RETURN(DescriptorRows rows, LandmarkDescriptors());
  out.landmarks.resize(records.size());
  for (size_t i = 0; i < records.size(); ++i) {
    const format::LandmarkRecord& r = records[i];
    Landmark& l = out.landmarks[i];
    l.landmark_id = r.landmark_id;
    for (int k = 0; k < 3; ++k) l.position[k] = r.position[k];
    for (int k = 0; k < 3; ++k) l.color[k] = r.color[k];
    l.mean_reprojection_error_px = r.mean_reprojection_error_px;
    HELIMAP_ASSIGN_OR_RETURN(Span<TrackElement> track, LandmarkTrack(i));
    l.track.assign(track.begin(), track.end());
    l.descriptor.assign(rows.Row(i), rows.Row(i) + rows.row_bytes);
  }

  out.tiles.reserve(m.header.num_tiles);
  for (size_t i = 0; i < m.header.num_tiles; ++i) {
    HELIMAP_ASSIGN_OR_RETURN(TileView v, Tile(i));
    featuredb::Tile t;
    t.col = v.col;
    t.row = v.row;
    t.landmark_indices.assign(v.landmark_indices.begin(), v.landmark_indices.end());
    t.image_ids.assign(v.image_ids.begin(), v.image_ids.end());
    t.descriptor_encoding = std::string(v.descriptor_encoding);
    t.codebook.assign(v.codebook.begin(), v.codebook.end());
    t.search_descriptors.assign(v.search_descriptors.begin(), v.search_descriptors.end());
    t.index_kind = std::string(v.index_kind);
    t.index_blob.assign(v.index_blob.begin(), v.index_blob.end());
    t.ortho_format = std::string(v.ortho_format);
    t.ortho_patch.assign(v.ortho_patch.begin(), v.ortho_patch.end());
    t.map_from_pixel = v.map_from_pixel;
    out.tiles.push_back(std::move(t));
  }
  if (has_elevation()) {
    HELIMAP_ASSIGN_OR_RETURN(ElevationModel e, Elevation());
    out.elevation = std::move(e);
  }
  return out;
}

Status PackageReader::VerifyAll() const {
  const Impl& m = *impl_;
  // Every checksum, whatever the options say.
  for (size_t i = 0; i < m.entries.size(); ++i) HELIMAP_RETURN_IF_ERROR(m.VerifyEntryChecksum(i));
  for (size_t i = 0; i < m.header.num_tiles; ++i) {
    const format::TileRecord* r = nullptr;
    HELIMAP_RETURN_IF_ERROR(m.TileRecordAt(i, &r));
    HELIMAP_RETURN_IF_ERROR(m.CheckTileStructure(i, *r));
    HELIMAP_RETURN_IF_ERROR(m.VerifyTileChecksums(i, *r));
  }
  // Padding between sections is not covered by a checksum, so it must be zero.
  {
    std::vector<std::pair<uint64_t, uint64_t>> ranges;
    for (const format::SectionEntry& e : m.entries)
      ranges.emplace_back(e.offset, e.offset + e.size);
    std::sort(ranges.begin(), ranges.end());
    uint64_t at = sizeof(format::FileHeader);
    ranges.emplace_back(m.header.section_table_offset, m.header.section_table_offset);
    for (const auto& [begin, end] : ranges) {
      for (uint64_t i = at; i < begin; ++i) {
        if (m.data[i] != 0) {
          return Status::Corruption(m.path + ": padding byte " + std::to_string(i) +
                                    " between sections is not zero");
        }
      }
      at = std::max(at, end);
    }
  }
  // Structure and cross-references: decode everything and run the writer's validation, which
  // checks ids, ranges, descriptor sizes and tracks.
  HELIMAP_ASSIGN_OR_RETURN(MapPackage package, ReadAll());
  // Images must partition the keypoints in order, and the names must exactly fill STRS.
  uint64_t expected_begin = 0, expected_name = 0;
  for (size_t i = 0; i < m.header.num_images; ++i) {
    const auto& r =
        reinterpret_cast<const format::ImageRecord*>(m.SectionData(SectionKind::kImages))[i];
    if (r.keypoint_begin != expected_begin || r.name_offset != expected_name || r.reserved != 0 ||
        (r.flags & ~3u) != 0) {
      return m.Corrupt(SectionKind::kImages,
                       "image " + std::to_string(i) + ": record out of order or reserved bits set");
    }
    expected_begin += r.num_keypoints;
    expected_name += r.name_size;
  }
  if (expected_begin != m.header.num_keypoints) {
    return m.Corrupt(SectionKind::kImages, "images do not cover every keypoint");
  }
  if (expected_name != m.Entry(SectionKind::kStrings)->size) {
    return m.Corrupt(SectionKind::kStrings, "names do not fill the section");
  }
  uint64_t expected_track = 0;
  Span<format::LandmarkRecord> records(
      reinterpret_cast<const format::LandmarkRecord*>(m.SectionData(SectionKind::kLandmarks)),
      m.header.num_landmarks);
  for (size_t i = 0; i < records.size(); ++i) {
    if (records[i].track_begin != expected_track) {
      return m.Corrupt(SectionKind::kLandmarks,
                       "landmark " + std::to_string(i) + ": track out of order");
    }
    expected_track += records[i].track_size;
  }
  if (expected_track != m.header.num_track_elements) {
    return m.Corrupt(SectionKind::kTracks, "landmarks do not cover every track element");
  }
  if (Status s = ValidatePackage(package); !s.ok()) {
    return Status::Corruption(m.path + ": " + s.message());
  }
  return Status::Ok();
}

}  // namespace featuredb
}  // namespace helimap
