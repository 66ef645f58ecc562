#include "featuredb/section_codec.h"

#include <cmath>
#include <cstring>

namespace helimap {
namespace featuredb {
namespace internal {

void ByteWriter::Pairs(const std::vector<std::pair<std::string, std::string>>& pairs) {
  U32(static_cast<uint32_t>(pairs.size()));
  for (const auto& [key, value] : pairs) {
    Str(key);
    Str(value);
  }
}

Status ByteReader::Raw(void* out, size_t n, const char* field) {
  if (n > size_ - pos_) return Error(std::string("truncated ") + field);
  if (n > 0) std::memcpy(out, data_ + pos_, n);
  pos_ += n;
  return Status::Ok();
}

Status ByteReader::Str(std::string* s, size_t max_size) {
  uint32_t n = 0;
  HELIMAP_RETURN_IF_ERROR(U32(&n));
  if (n > remaining()) return Error("string length " + std::to_string(n) + " exceeds the section");
  if (n > max_size) return Error("string length " + std::to_string(n) + " exceeds the limit");
  s->assign(reinterpret_cast<const char*>(data_ + pos_), n);
  pos_ += n;
  return Status::Ok();
}

Status ByteReader::Pairs(std::vector<std::pair<std::string, std::string>>* pairs) {
  uint32_t n = 0;
  HELIMAP_RETURN_IF_ERROR(U32(&n));
  // Each pair takes at least 8 bytes, which bounds the allocation by the section size.
  if (n > remaining() / 8) return Error("pair count " + std::to_string(n) + " exceeds the section");
  pairs->clear();
  pairs->reserve(n);
  for (uint32_t i = 0; i < n; ++i) {
    std::string key, value;
    HELIMAP_RETURN_IF_ERROR(Str(&key));
    HELIMAP_RETURN_IF_ERROR(Str(&value));
    pairs->emplace_back(std::move(key), std::move(value));
  }
  return Status::Ok();
}

Status ByteReader::ExpectEnd() const {
  if (pos_ != size_) return Error(std::to_string(size_ - pos_) + " unexpected trailing bytes");
  return Status::Ok();
}

namespace {
constexpr uint32_t kMetaLayoutVersion = 1;
}  // namespace

std::string EncodeMeta(const MetaSection& meta) {
  ByteWriter w;
  w.U32(kMetaLayoutVersion);
  const PackageMetadata& m = meta.metadata;
  w.I64(m.creation_time_unix_s);
  w.Str(m.producer);
  w.Str(m.dataset_name);
  w.U32(m.source_image_count);
  w.Pairs(m.extra);
  const FeatureConfig& f = meta.feature_config;
  w.Str(f.extractor);
  w.Str(f.equalization);
  w.U32(static_cast<uint32_t>(f.descriptor_type));
  w.U32(f.descriptor_dim);
  w.Pairs(f.parameters);
  const GeoFrame& g = meta.geo_frame;
  w.U32(g.has_geo ? 1 : 0);
  w.Str(g.ellipsoid.name);
  w.F64(g.ellipsoid.a_m);
  w.F64(g.ellipsoid.f);
  w.F64(g.origin_lat_deg);
  w.F64(g.origin_lon_deg);
  w.F64(g.origin_alt_m);
  w.F64(g.enu_from_map_scale);
  for (double v : g.enu_from_map_q) w.F64(v);
  for (double v : g.enu_from_map_t) w.F64(v);
  for (double v : meta.extent.min_m) w.F64(v);
  for (double v : meta.extent.max_m) w.F64(v);
  return std::move(w.bytes());
}

Status DecodeMeta(const uint8_t* data, size_t size, const std::string& what, MetaSection* meta) {
  ByteReader r(data, size, what);
  uint32_t layout = 0;
  HELIMAP_RETURN_IF_ERROR(r.U32(&layout));
  if (layout != kMetaLayoutVersion) {
    return r.Error("unknown META layout version " + std::to_string(layout));
  }
  PackageMetadata& m = meta->metadata;
  HELIMAP_RETURN_IF_ERROR(r.I64(&m.creation_time_unix_s));
  HELIMAP_RETURN_IF_ERROR(r.Str(&m.producer));
  HELIMAP_RETURN_IF_ERROR(r.Str(&m.dataset_name));
  HELIMAP_RETURN_IF_ERROR(r.U32(&m.source_image_count));
  HELIMAP_RETURN_IF_ERROR(r.Pairs(&m.extra));
  FeatureConfig& f = meta->feature_config;
  HELIMAP_RETURN_IF_ERROR(r.Str(&f.extractor));
  HELIMAP_RETURN_IF_ERROR(r.Str(&f.equalization));
  uint32_t type = 0;
  HELIMAP_RETURN_IF_ERROR(r.U32(&type));
  f.descriptor_type = static_cast<DescriptorType>(type);
  HELIMAP_RETURN_IF_ERROR(r.U32(&f.descriptor_dim));
  HELIMAP_RETURN_IF_ERROR(r.Pairs(&f.parameters));
  GeoFrame& g = meta->geo_frame;
  uint32_t has_geo = 0;
  HELIMAP_RETURN_IF_ERROR(r.U32(&has_geo));
  if (has_geo > 1) return r.Error("has_geo must be 0 or 1");
  g.has_geo = has_geo == 1;
  HELIMAP_RETURN_IF_ERROR(r.Str(&g.ellipsoid.name));
  HELIMAP_RETURN_IF_ERROR(r.F64(&g.ellipsoid.a_m));
  HELIMAP_RETURN_IF_ERROR(r.F64(&g.ellipsoid.f));
  HELIMAP_RETURN_IF_ERROR(r.F64(&g.origin_lat_deg));
  HELIMAP_RETURN_IF_ERROR(r.F64(&g.origin_lon_deg));
  HELIMAP_RETURN_IF_ERROR(r.F64(&g.origin_alt_m));
  HELIMAP_RETURN_IF_ERROR(r.F64(&g.enu_from_map_scale));
  for (double& v : g.enu_from_map_q) HELIMAP_RETURN_IF_ERROR(r.F64(&v));
  for (double& v : g.enu_from_map_t) HELIMAP_RETURN_IF_ERROR(r.F64(&v));
  for (double& v : meta->extent.min_m) HELIMAP_RETURN_IF_ERROR(r.F64(&v));
  for (double& v : meta->extent.max_m) HELIMAP_RETURN_IF_ERROR(r.F64(&v));
  HELIMAP_RETURN_IF_ERROR(r.ExpectEnd());
  if (Status s = f.Check(); !s.ok()) return Status::Corruption(what + ": " + s.message());
  if (Status s = g.Check(); !s.ok()) return Status::Corruption(what + ": " + s.message());
  return Status::Ok();
}

std::string EncodeCameras(const std::vector<Camera>& cameras) {
  ByteWriter w;
  for (const Camera& c : cameras) {
    w.U32(c.camera_id);
    w.I32(static_cast<int32_t>(c.model));
    w.U32(c.width);
    w.U32(c.height);
    w.U32(static_cast<uint32_t>(c.params.size()));
    for (double p : c.params) w.F64(p);
  }
  return std::move(w.bytes());
}

Status DecodeCameras(const uint8_t* data, size_t size, uint64_t count, const std::string& what,
                     std::vector<Camera>* cameras) {
  ByteReader r(data, size, what);
  // A camera takes at least 20 bytes; bounds the allocation before trusting `count`.
  if (count > size / 20) {
    return Status::Corruption(what + ": camera count " + std::to_string(count) +
                              " does not fit the section's " + std::to_string(size) + " bytes");
  }
  cameras->clear();
  cameras->reserve(count);
  for (uint64_t i = 0; i < count; ++i) {
    Camera c;
    int32_t model = 0;
    uint32_t num_params = 0;
    HELIMAP_RETURN_IF_ERROR(r.U32(&c.camera_id));
    HELIMAP_RETURN_IF_ERROR(r.I32(&model));
    HELIMAP_RETURN_IF_ERROR(r.U32(&c.width));
    HELIMAP_RETURN_IF_ERROR(r.U32(&c.height));
    HELIMAP_RETURN_IF_ERROR(r.U32(&num_params));
    c.model = static_cast<CameraModel>(model);
    const int expected = CameraModelNumParams(c.model);
    if (expected == 0)
      return r.Error("camera " + std::to_string(i) + ": unknown model number " +
                     std::to_string(model));
    if (num_params != static_cast<uint32_t>(expected)) {
      return r.Error("camera " + std::to_string(i) + ": " + std::to_string(num_params) +
                     " parameters, model " + CameraModelName(c.model) + " has " +
                     std::to_string(expected));
    }
    c.params.resize(num_params);
    for (double& p : c.params) HELIMAP_RETURN_IF_ERROR(r.F64(&p));
    cameras->push_back(std::move(c));
  }
  return r.ExpectEnd();
}

bool IsValidPackageId(const std::string& hex) {
  if (hex.size() != 32) return false;
  for (char c : hex) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

void PackageIdToBytes(const std::string& hex, uint8_t bytes[16]) {
  auto nibble = [](char c) { return c <= '9' ? c - '0' : c - 'a' + 10; };
  for (int i = 0; i < 16; ++i) {
    bytes[i] = static_cast<uint8_t>(nibble(hex[2 * i]) << 4 | nibble(hex[2 * i + 1]));
  }
}

std::string PackageIdFromBytes(const uint8_t bytes[16]) {
  static const char kHex[] = "0123456789abcdef";
  std::string out(32, '0');
  for (int i = 0; i < 16; ++i) {
    out[2 * i] = kHex[bytes[i] >> 4];
    out[2 * i + 1] = kHex[bytes[i] & 15];
  }
  return out;
}

}  // namespace internal
}  // namespace featuredb
}  // namespace helimap
