// The `.hmap` byte layout: fixed-size records shared by the writer and the reader. A reader maps
// the file and reinterprets aligned section bytes as these structs (zero copy), which is why every
// record has explicit padding, a static size and only little-endian scalars. The authoritative
// description, precise enough to write an independent reader, is docs/featuredb_format.md; keep
// the two in sync.
//
//   [FileHeader, 128 bytes at offset 0]
//   [section 0][pad][section 1][pad] ...     every section starts at a multiple of kSectionAlign
//   [section table: num_sections SectionEntry records]
//
// Every section is covered by an XXH3-64 checksum in its table entry; the table by a checksum in
// the header; the header by its own last 8 bytes.
#pragma once

#include <cstddef>
#include <cstdint>

#include "featuredb/map_data.h"

namespace helimap {
namespace featuredb {
namespace format {

// "HMAPPKG" followed by 0x1A (stops `type`-ing the file on a terminal, like PNG's).
inline constexpr char kMagic[8] = {'H', 'M', 'A', 'P', 'P', 'K', 'G', '\x1a'};
inline constexpr uint32_t kVersionMajor = 1;   // Readers reject other majors.
inline constexpr uint32_t kVersionMinor = 0;   // Readers accept any minor of their major.
inline constexpr uint64_t kSectionAlign = 64;  // Section start alignment, bytes (cache line).
inline constexpr uint32_t kMaxSections = 64;   // Upper bound a reader accepts.

// Section kinds; the four ASCII characters are stored little-endian as a uint32 ("META" -> 'M'
// is the first byte in the file).
constexpr uint32_t FourCc(char a, char b, char c, char d) {
  return uint32_t(uint8_t(a)) | uint32_t(uint8_t(b)) << 8 | uint32_t(uint8_t(c)) << 16 |
         uint32_t(uint8_t(d)) << 24;
}
enum class SectionKind : uint32_t {
  kMetadata = FourCc('M', 'E', 'T', 'A'),   // Provenance, feature config, geo frame.
  kCameras = FourCc('C', 'A', 'M', 'S'),    // Camera records.
  kImages = FourCc('I', 'M', 'G', 'S'),     // ImageRecord[num_images].
  kStrings = FourCc('S', 'T', 'R', 'S'),    // Concatenated names (image names, tile names).
  kKeypoints = FourCc('K', 'P', 'T', 'S'),  // Keypoint[num_keypoints], image by image.
  kKeypointDescriptors = FourCc('K', 'D', 'S', 'C'),  // Rows, same order as kKeypoints.
  kLandmarks = FourCc('L', 'M', 'K', 'S'),            // LandmarkRecord[num_landmarks].
  kTracks = FourCc('T', 'R', 'C', 'K'),               // TrackElement[], landmark by landmark.
  kLandmarkDescriptors = FourCc('L', 'D', 'S', 'C'),  // Rows, same order as kLandmarks.
  kTiles = FourCc('T', 'I', 'L', 'E'),                // TileGridRecord + TileRecord[num_tiles].
  kTileIndices = FourCc('T', 'I', 'D', 'X'),          // uint32 landmark indices and image ids.
  kTileBlobs = FourCc('T', 'B', 'L', 'B'),            // Tile blobs, each 64-byte aligned.
  kElevation = FourCc('E', 'L', 'E', 'V'),            // ElevationRecord + float heights.
};
// "META", "CAMS", ...: the four characters of a kind.
const char* SectionKindName(SectionKind kind);

// The first 128 bytes of the file.
struct FileHeader {
  char magic[8];                    // kMagic.
  uint32_t version_major;           // kVersionMajor.
  uint32_t version_minor;           // kVersionMinor.
  uint32_t header_size;             // sizeof(FileHeader) = 128.
  uint32_t num_sections;            // Entries in the section table (<= kMaxSections).
  uint64_t section_table_offset;    // Offset of the table, a multiple of 8.
  uint64_t file_size;               // Total bytes; a reader rejects any other size.
  uint64_t section_table_checksum;  // XXH3-64 of the table bytes.
  uint64_t num_images;              // Counts, duplicated here so `info` needs no section.
  uint64_t num_keypoints;
  uint64_t num_landmarks;
  uint64_t num_track_elements;
  uint64_t num_tiles;
  uint32_t descriptor_row_bytes;  // FeatureConfig::DescriptorBytes().
  uint32_t flags;                 // Bit 0: has geo frame; bit 1: has elevation. Others 0.
  uint8_t package_id[16];         // The 128-bit id, big-endian (hex string order).
  uint64_t reserved;              // 0.
  uint64_t header_checksum;       // XXH3-64 of bytes [0, 120) of this header.
};
static_assert(sizeof(FileHeader) == 128, "FileHeader is 128 bytes");

// One entry of the section table.
struct SectionEntry {
  uint32_t kind;         // SectionKind.
  uint32_t record_size;  // Bytes per record for array sections, 0 for variable sections.
  uint64_t offset;       // Start, a multiple of kSectionAlign.
  uint64_t size;         // Bytes (without trailing padding).
  uint64_t count;        // Records (array sections) or items (see the format doc).
  uint64_t checksum;     // XXH3-64 of the `size` bytes.
  uint64_t reserved;     // 0.
};
static_assert(sizeof(SectionEntry) == 48, "SectionEntry is 48 bytes");

// One map image in the kImages section.
struct ImageRecord {
  uint32_t image_id;
  uint32_t camera_id;
  double cam_from_map_q[4];  // qw, qx, qy, qz.
  double cam_from_map_t[3];  // Metres.
  double capture_time_s;     // Valid when flags bit 0.
  double gps[5];             // lat_deg, lon_deg, alt_m, horizontal_std_m, vertical_std_m;
                             // valid when flags bit 1.
  uint64_t keypoint_begin;   // First keypoint (index into kKeypoints and its descriptor rows).
  uint32_t num_keypoints;    // Keypoints of this image.
  uint32_t flags;            // Bit 0: has capture time; bit 1: has GPS prior.
  uint64_t name_offset;      // Name bytes in kStrings.
  uint32_t name_size;
  uint32_t reserved;  // 0.
};
static_assert(sizeof(ImageRecord) == 144, "ImageRecord is 144 bytes");

// One landmark in the kLandmarks section. Its descriptor is row `index` of kLandmarkDescriptors.
struct LandmarkRecord {
  uint64_t landmark_id;
  double position[3];  // Map frame, metres.
  float mean_reprojection_error_px;
  uint8_t color[3];      // RGB.
  uint8_t reserved0;     // 0.
  uint64_t track_begin;  // First TrackElement in kTracks.
  uint32_t track_size;   // TrackElements of this landmark.
  uint32_t reserved1;    // 0.
};
static_assert(sizeof(LandmarkRecord) == 56, "LandmarkRecord is 56 bytes");

// A byte range inside the kTileBlobs section with its own checksum, so that one tile can be
// verified without hashing the others.
struct BlobRef {
  uint64_t offset;    // From the start of kTileBlobs; a multiple of 64.
  uint64_t size;      // Bytes; 0 for an absent blob.
  uint64_t checksum;  // XXH3-64 of the bytes.
};
static_assert(sizeof(BlobRef) == 24, "BlobRef is 24 bytes");

// A short name (descriptor encoding, index kind, ortho format) stored inline, NUL padded.
struct ShortName {
  char chars[24];
};

// Starts the kTiles section.
struct TileGridRecord {
  double origin_x_m;
  double origin_y_m;
  double tile_size_x_m;
  double tile_size_y_m;
  uint32_t num_cols;
  uint32_t num_rows;
  uint64_t num_tiles;  // TileRecords that follow.
};
static_assert(sizeof(TileGridRecord) == 48, "TileGridRecord is 48 bytes");

// One tile, after the TileGridRecord.
struct TileRecord {
  uint32_t col;
  uint32_t row;
  uint64_t landmark_indices_begin;  // uint32 offset (in elements) into kTileIndices.
  uint64_t num_landmark_indices;
  uint64_t image_ids_begin;  // uint32 offset (in elements) into kTileIndices.
  uint64_t num_image_ids;
  ShortName descriptor_encoding;
  ShortName index_kind;
  ShortName ortho_format;
  BlobRef codebook;
  BlobRef search_descriptors;
  BlobRef index_blob;
  BlobRef ortho_patch;
  double map_from_pixel[6];
  uint64_t indices_checksum;  // XXH3-64 of this tile's landmark indices then image ids.
};
static_assert(sizeof(TileRecord) == 8 + 32 + 72 + 96 + 48 + 8, "TileRecord layout");

// Starts the kElevation section; num_rows*num_cols floats follow at offset 64.
struct ElevationRecord {
  double origin_x_m;
  double origin_y_m;
  double cell_size_m;
  uint32_t num_cols;
  uint32_t num_rows;
  uint8_t reserved[32];  // 0.
};
static_assert(sizeof(ElevationRecord) == 64, "ElevationRecord is 64 bytes");

}  // namespace format
}  // namespace featuredb
}  // namespace helimap
