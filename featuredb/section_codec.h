// Internal to featuredb: encoding of the two variable-length sections (META and CAMS) and the
// bounds-checked byte cursor both directions use. Layout: docs/featuredb_format.md, "META" and
// "CAMS".
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "base/status.h"
#include "featuredb/map_data.h"
#include "featuredb/package_reader.h"

namespace helimap {
namespace featuredb {
namespace internal {

// Appends little-endian scalars and length-prefixed strings to a byte string.
class ByteWriter {
 public:
  void U8(uint8_t v) { out_.push_back(static_cast<char>(v)); }
  void U32(uint32_t v) { Raw(&v, 4); }
  void I32(int32_t v) { Raw(&v, 4); }
  void U64(uint64_t v) { Raw(&v, 8); }
  void I64(int64_t v) { Raw(&v, 8); }
  void F64(double v) { Raw(&v, 8); }
  // uint32 length, then the bytes.
  void Str(const std::string& s) {
    U32(static_cast<uint32_t>(s.size()));
    out_.append(s);
  }
  // uint32 count, then (key, value) strings.
  void Pairs(const std::vector<std::pair<std::string, std::string>>& pairs);
  void Raw(const void* data, size_t size) { out_.append(static_cast<const char*>(data), size); }
  std::string& bytes() { return out_; }

 private:
  std::string out_;
};

// Reads what ByteWriter wrote, never past `size`; every read failure is a Corruption naming
// `what` (e.g. "map.hmap: section META").
class ByteReader {
 public:
  ByteReader(const uint8_t* data, size_t size, std::string what)
      : data_(data), size_(size), what_(std::move(what)) {}
  Status U8(uint8_t* v) { return Raw(v, 1, "uint8"); }
  Status U32(uint32_t* v) { return Raw(v, 4, "uint32"); }
  Status I32(int32_t* v) { return Raw(v, 4, "int32"); }
  Status U64(uint64_t* v) { return Raw(v, 8, "uint64"); }
  Status I64(int64_t* v) { return Raw(v, 8, "int64"); }
  Status F64(double* v) { return Raw(v, 8, "float64"); }
  // A string of at most `max_size` bytes.
  Status Str(std::string* s, size_t max_size = size_t{1} << 20);
  Status Pairs(std::vector<std::pair<std::string, std::string>>* pairs);
  Status Raw(void* out, size_t n, const char* field);
  size_t remaining() const { return size_ - pos_; }
  // Corruption unless every byte was consumed.
  Status ExpectEnd() const;
  Status Error(const std::string& problem) const {
    return Status::Corruption(what_ + ": " + problem + " at byte " + std::to_string(pos_));
  }

 private:
  const uint8_t* data_;
  size_t size_;
  size_t pos_ = 0;
  std::string what_;
};

// The decoded META section (the package id lives in the file header, not here).
struct MetaSection {
  PackageMetadata metadata;  // package_id left empty.
  FeatureConfig feature_config;
  GeoFrame geo_frame;
  Extent extent;
};

std::string EncodeMeta(const MetaSection& meta);
// Decodes and checks (FeatureConfig::Check(), GeoFrame::Check()); `what` names the section.
Status DecodeMeta(const uint8_t* data, size_t size, const std::string& what, MetaSection* meta);

std::string EncodeCameras(const std::vector<Camera>& cameras);
// Decodes exactly `count` cameras; rejects unknown models and wrong parameter counts.
Status DecodeCameras(const uint8_t* data, size_t size, uint64_t count, const std::string& what,
                     std::vector<Camera>* cameras);

// Package id: 32 lowercase hex digits <-> 16 bytes.
bool IsValidPackageId(const std::string& hex);
void PackageIdToBytes(const std::string& hex, uint8_t bytes[16]);
std::string PackageIdFromBytes(const uint8_t bytes[16]);

}  // namespace internal
}  // namespace featuredb
}  // namespace helimap
