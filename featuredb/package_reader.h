// Reading a `.hmap` map package lazily and without copying (layout: docs/featuredb_format.md).
//
// PackageReader::Open() maps the file read-only and reads only the header, the section table and
// the small metadata section (provenance, feature configuration, geo frame, cameras, tile grid).
// Everything else is touched when asked for: Landmarks() returns a span over the mapped landmark
// records, Image(i) the keypoints and descriptor rows of one image, Tile(i) the index lists and
// blobs of one tile. Nothing a file says is trusted before it is checked: the header and table
// checksums and every offset, size and count are validated against the file at Open(); each
// accessor validates the ranges it dereferences; and each section's (or tile blob's) checksum is
// verified the first time it is touched (Options::verify_checksums). VerifyAll() checks
// everything, including cross-references. Any mismatch is a kCorruption Status naming the file and
// the section, e.g. "map.hmap: section LMKS: checksum mismatch".
//
// Thread-safety: after Open(), all const methods may be called concurrently. Returned views point
// into the mapping and are valid while the PackageReader is alive (moving it keeps them valid).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "base/status.h"
#include "featuredb/format.h"
#include "featuredb/map_data.h"

namespace helimap {
namespace featuredb {

// A read-only view of `size()` contiguous T (C++17 has no std::span).
template <typename T>
class Span {
 public:
  Span() = default;
  Span(const T* data, size_t size) : data_(data), size_(size) {}
  const T* data() const { return data_; }
  size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  const T& operator[](size_t i) const { return data_[i]; }
  const T* begin() const { return data_; }
  const T* end() const { return data_ + size_; }

 private:
  const T* data_ = nullptr;
  size_t size_ = 0;
};

// `rows` descriptor rows of `row_bytes` bytes each, contiguous: row i starts at data + i*row_bytes.
// Wrap with cv::Mat(rows, dim, type, (void*)data) without copying.
struct DescriptorRows {
  const uint8_t* data = nullptr;
  size_t rows = 0;
  size_t row_bytes = 0;
  const uint8_t* Row(size_t i) const { return data + i * row_bytes; }
};

// Zero-copy view of one map image.
struct ImageView {
  const format::ImageRecord* record = nullptr;  // Id, camera, pose, time, GPS (see flags).
  std::string_view name;
  Span<Keypoint> keypoints;
  DescriptorRows descriptors;  // keypoints.size() rows.
};

// Zero-copy view of one tile.
struct TileView {
  uint32_t col = 0;
  uint32_t row = 0;
  Span<uint32_t> landmark_indices;  // Indices into Landmarks(), each validated < num_landmarks.
  Span<uint32_t> image_ids;
  std::string_view descriptor_encoding;
  Span<uint8_t> codebook;
  Span<uint8_t> search_descriptors;
  std::string_view index_kind;
  Span<uint8_t> index_blob;
  std::string_view ortho_format;
  Span<uint8_t> ortho_patch;
  std::array<double, 6> map_from_pixel = {1, 0, 0, 0, 1, 0};  // See Tile::map_from_pixel.
};

// Size and checksum of one section, for `featuredb info`.
struct SectionInfo {
  std::string name;  // "META", "LMKS", ...
  uint64_t offset = 0;
  uint64_t size = 0;
  uint64_t count = 0;
  uint32_t record_size = 0;
  uint64_t checksum = 0;
};

// The axis-aligned bounding box of the landmark positions in the map frame (stored in META, so it
// needs no landmark access); empty (min > max) for a package without landmarks.
struct Extent {
  std::array<double, 3> min_m = {0, 0, 0};
  std::array<double, 3> max_m = {0, 0, 0};
  bool empty() const { return min_m[0] > max_m[0]; }
};

class PackageReader {
 public:
  struct Options {
    // Verify a section's checksum the first time an accessor touches it (and a tile's blobs when
    // Tile() returns them). Costs one pass over the touched bytes (~10 GB/s); turn off only when
    // the file was verified already (e.g. by VerifyAll() after upload).
    bool verify_checksums = true;
    Status Check() const { return Status::Ok(); }
  };

  PackageReader();
  ~PackageReader();
  PackageReader(PackageReader&&) noexcept;
  PackageReader& operator=(PackageReader&&) noexcept;
  PackageReader(const PackageReader&) = delete;
  PackageReader& operator=(const PackageReader&) = delete;

  // Maps `path` and validates the header, section table and metadata. NotFound / IoError for an
  // unreadable file, Corruption naming the section for bad bytes, Unsupported for another major
  // format version.
  static Expected<PackageReader> Open(const std::string& path, const Options& options);
  static Expected<PackageReader> Open(const std::string& path) { return Open(path, Options()); }
  // Same, over bytes in memory (tests, fuzzing); `name` is used in error messages.
  static Expected<PackageReader> OpenBuffer(std::string bytes, const std::string& name,
                                            const Options& options);

  const std::string& path() const;
  uint32_t version_major() const;
  uint32_t version_minor() const;
  uint64_t file_size() const;
  std::vector<SectionInfo> sections() const;

  // Decoded at Open().
  const PackageMetadata& metadata() const;
  const FeatureConfig& feature_config() const;
  const GeoFrame& geo_frame() const;
  const std::vector<Camera>& cameras() const;
  const TileGrid& tile_grid() const;
  const Extent& extent() const;
  bool has_elevation() const;

  size_t num_images() const;
  size_t num_keypoints() const;
  size_t num_landmarks() const;
  size_t num_track_elements() const;
  size_t num_tiles() const;

  // The image record at `index` (< num_images()), its name, keypoints and descriptor rows.
  Expected<ImageView> Image(size_t index) const;
  // All landmark records, in package order (landmark index = position in this span).
  Expected<Span<format::LandmarkRecord>> Landmarks() const;
  // All landmark descriptor rows; row i belongs to landmark index i.
  Expected<DescriptorRows> LandmarkDescriptors() const;
  // The track of landmark `index` (< num_landmarks()), range-checked against the track section.
  Expected<Span<TrackElement>> LandmarkTrack(size_t index) const;
  // Tile `index` (< num_tiles()); verifies only this tile's index lists and blobs.
  Expected<TileView> Tile(size_t index) const;
  // The elevation grid, copied (NotFound when the package has none).
  Expected<ElevationModel> Elevation() const;

  // Decodes everything into a MapPackage (copies). ReadAll() of a written package equals the
  // written MapPackage field by field (with the id and creation time actually stored).
  Expected<MapPackage> ReadAll() const;

  // Verifies every section checksum and every structural rule of docs/featuredb_format.md
  // (ranges, ordering, cross-references: track image ids and keypoint indices, keypoint landmark
  // ids, tile references). OK when the package is sound; otherwise the first failure, naming the
  // section.
  Status VerifyAll() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace featuredb
}  // namespace helimap
