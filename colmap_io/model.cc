#include "colmap_io/model.h"

#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string_view>
#include <type_traits>
#include <unordered_map>

#include "base/file_util.h"

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "colmap_io assumes a little-endian host (COLMAP's binary files are little-endian)"
#endif

namespace helimap::colmap {
namespace {

struct ModelInfo {
  const char* name;
  int num_params;
};

constexpr ModelInfo kModels[kNumCameraModels] = {{"SIMPLE_PINHOLE", 3},
                                                 {"PINHOLE", 4},
                                                 {"SIMPLE_RADIAL", 4},
                                                 {"RADIAL", 5},
                                                 {"OPENCV", 8},
                                                 {"OPENCV_FISHEYE", 8},
                                                 {"FULL_OPENCV", 12},
                                                 {"FOV", 5},
                                                 {"SIMPLE_RADIAL_FISHEYE", 4},
                                                 {"RADIAL_FISHEYE", 5},
                                                 {"THIN_PRISM_FISHEYE", 12}};

// Smallest encodings of one record, used to bound counts by the bytes left before allocating.
constexpr size_t kMinCameraBytes = 4 + 4 + 8 + 8 + 3 * 8;
constexpr size_t kMinImageBytes = 4 + 4 * 8 + 3 * 8 + 4 + 1 + 8;
constexpr size_t kPoint2DBytes = 8 + 8 + 8;
constexpr size_t kMinPoint3DBytes = 8 + 3 * 8 + 3 + 8 + 8;
constexpr size_t kTrackElementBytes = 4 + 4;

// Bounds-checked little-endian reader over a byte buffer.
class ByteReader {
 public:
  ByteReader(const uint8_t* data, size_t size) : data_(data), size_(size) {}

  size_t remaining() const { return size_ - pos_; }
  size_t pos() const { return pos_; }

  template <typename T>
  bool Read(T* out) {
    static_assert(std::is_trivially_copyable_v<T>);
    if (remaining() < sizeof(T)) return false;
    std::memcpy(out, data_ + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }

  // Reads bytes up to and including a '\0'; false if the buffer ends first.
  bool ReadCString(std::string* out) {
    const void* end = remaining() == 0 ? nullptr : std::memchr(data_ + pos_, '\0', remaining());
    if (end == nullptr) return false;
    const size_t len = static_cast<const uint8_t*>(end) - (data_ + pos_);
    out->assign(reinterpret_cast<const char*>(data_ + pos_), len);
    pos_ += len + 1;
    return true;
  }

 private:
  const uint8_t* data_;
  size_t size_;
  size_t pos_ = 0;
};

template <typename T>
void Put(std::string* out, T value) {
  static_assert(std::is_trivially_copyable_v<T>);
  char buf[sizeof(T)];
  std::memcpy(buf, &value, sizeof(T));
  out->append(buf, sizeof(T));
}

Status Truncated(const char* file, const std::string& record, const ByteReader& r) {
  return Status::Corruption(std::string(file) + ": " + record + " truncated at byte " +
                            std::to_string(r.pos()) + " (file ends early or a count is wrong)");
}

Status BadCount(const char* file, const std::string& what, uint64_t count, size_t left) {
  return Status::Corruption(std::string(file) + ": " + what + " " + std::to_string(count) +
                            " exceeds what the remaining " + std::to_string(left) +
                            " bytes can hold");
}

Status TrailingBytes(const char* file, const ByteReader& r) {
  return Status::Corruption(std::string(file) + ": " + std::to_string(r.remaining()) +
                            " unexpected trailing bytes after the last record at byte " +
                            std::to_string(r.pos()));
}

// Shortest decimal that reads back to the same double (std::to_chars), so text models round-trip
// exactly; COLMAP itself prints 17 significant digits, which reads back identically.
void AppendDouble(std::string* out, double v) {
  char buf[64];
  const std::to_chars_result r = std::to_chars(buf, buf + sizeof(buf), v);
  out->append(buf, r.ptr);
}

template <typename Int>
void AppendInt(std::string* out, Int v) {
  char buf[32];
  const std::to_chars_result r = std::to_chars(buf, buf + sizeof(buf), v);
  out->append(buf, r.ptr);
}

// ---- text parsing helpers ----------------------------------------------------------------

bool IsSpace(char c) { return std::isspace(static_cast<unsigned char>(c)) != 0; }

// Tokens of a line; views into `line`.
void SplitWhitespace(std::string_view line, std::vector<std::string_view>* tokens) {
  tokens->clear();
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && IsSpace(line[i])) ++i;
    size_t j = i;
    while (j < line.size() && !IsSpace(line[j])) ++j;
    if (j > i) tokens->push_back(line.substr(i, j - i));
    i = j;
  }
}

bool IsBlankOrComment(std::string_view line) {
  for (char c : line) {
    if (IsSpace(c)) continue;
    return c == '#';
  }
  return true;
}

bool ParseDouble(std::string_view s, double* out) {
  if (s.empty()) return false;
  const std::from_chars_result r = std::from_chars(s.data(), s.data() + s.size(), *out);
  if (r.ec == std::errc() && r.ptr == s.data() + s.size()) return true;
  // from_chars rejects a leading '+' and reports out-of-range values; strtod accepts both
  // (overflow gives inf, underflow a denormal or zero), as COLMAP's std::stold-based reader does.
  const std::string copy(s);
  char* end = nullptr;
  const double v = std::strtod(copy.c_str(), &end);
  if (end != copy.c_str() + copy.size()) return false;
  *out = v;
  return true;
}

template <typename Int>
bool ParseInt(std::string_view s, Int* out) {
  if (s.empty()) return false;
  const std::from_chars_result r = std::from_chars(s.data(), s.data() + s.size(), *out);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

bool ParseInt64(std::string_view s, int64_t* out) { return ParseInt(s, out); }
bool ParseUint64(std::string_view s, uint64_t* out) { return ParseInt(s, out); }
bool ParseUint32(std::string_view s, uint32_t* out) { return ParseInt(s, out); }

// Splits text into lines (views into `text`); index i is line i + 1. Handles "\r\n".
std::vector<std::string_view> SplitLines(std::string_view text) {
  std::vector<std::string_view> lines;
  size_t start = 0;
  while (start < text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = text.substr(start, end - start);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    lines.push_back(line);
    start = end + 1;
  }
  return lines;
}

Status LineError(const char* file, size_t line_no, const std::string& problem) {
  return Status::Corruption(std::string(file) + " line " + std::to_string(line_no) + ": " +
                            problem);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Camera models
// ---------------------------------------------------------------------------------------------

bool IsValidCameraModelId(int32_t id) { return id >= 0 && id < kNumCameraModels; }

const char* CameraModelName(CameraModelId id) {
  const int32_t i = static_cast<int32_t>(id);
  return IsValidCameraModelId(i) ? kModels[i].name : "UNKNOWN";
}

Expected<CameraModelId> CameraModelIdFromName(const std::string& name) {
  for (int i = 0; i < kNumCameraModels; ++i) {
    if (name == kModels[i].name) return static_cast<CameraModelId>(i);
  }
  return Status::NotFound("unknown COLMAP camera model '" + name + "'");
}

int CameraModelNumParams(CameraModelId id) {
  const int32_t i = static_cast<int32_t>(id);
  return IsValidCameraModelId(i) ? kModels[i].num_params : 0;
}

// ---------------------------------------------------------------------------------------------
// Equality
// ---------------------------------------------------------------------------------------------

bool Camera::operator==(const Camera& o) const {
  return camera_id == o.camera_id && model_id == o.model_id && width == o.width &&
         height == o.height && params == o.params;
}

bool Point2D::operator==(const Point2D& o) const {
  return x == o.x && y == o.y && point3d_id == o.point3d_id;
}

bool Image::operator==(const Image& o) const {
  return image_id == o.image_id && qvec == o.qvec && tvec == o.tvec && camera_id == o.camera_id &&
         name == o.name && points2d == o.points2d;
}

bool Point3D::operator==(const Point3D& o) const {
  return point3d_id == o.point3d_id && xyz == o.xyz && rgb == o.rgb && error == o.error &&
         track == o.track;
}

bool Reconstruction::operator==(const Reconstruction& o) const {
  return cameras == o.cameras && images == o.images && points3d == o.points3d;
}

// ---------------------------------------------------------------------------------------------
// Binary parsers
// ---------------------------------------------------------------------------------------------

Expected<std::map<uint32_t, Camera>> ParseCamerasBin(const uint8_t* data, size_t size) {
  constexpr const char* kFile = "cameras.bin";
  ByteReader r(data, size);
  uint64_t count = 0;
  if (!r.Read(&count)) return Truncated(kFile, "camera count", r);
  if (count > r.remaining() / kMinCameraBytes) {
    return BadCount(kFile, "camera count", count, r.remaining());
  }
  std::map<uint32_t, Camera> cameras;
  for (uint64_t i = 0; i < count; ++i) {
    const std::string rec = "camera record " + std::to_string(i);
    Camera cam;
    int32_t model = 0;
    if (!r.Read(&cam.camera_id) || !r.Read(&model) || !r.Read(&cam.width) || !r.Read(&cam.height)) {
      return Truncated(kFile, rec, r);
    }
    if (!IsValidCameraModelId(model)) {
      return Status::Corruption(std::string(kFile) + ": " + rec + " (camera_id " +
                                std::to_string(cam.camera_id) + ") has unknown model id " +
                                std::to_string(model));
    }
    cam.model_id = static_cast<CameraModelId>(model);
    cam.params.resize(CameraModelNumParams(cam.model_id));
    for (double& p : cam.params) {
      if (!r.Read(&p)) return Truncated(kFile, rec, r);
    }
    if (!cameras.emplace(cam.camera_id, cam).second) {
      return Status::Corruption(std::string(kFile) + ": duplicate camera_id " +
                                std::to_string(cam.camera_id));
    }
  }
  if (r.remaining() != 0) return TrailingBytes(kFile, r);
  return cameras;
}

Expected<std::map<uint32_t, Image>> ParseImagesBin(const uint8_t* data, size_t size) {
  constexpr const char* kFile = "images.bin";
  ByteReader r(data, size);
  uint64_t count = 0;
  if (!r.Read(&count)) return Truncated(kFile, "image count", r);
  if (count > r.remaining() / kMinImageBytes) {
    return BadCount(kFile, "image count", count, r.remaining());
  }
  std::map<uint32_t, Image> images;
  for (uint64_t i = 0; i < count; ++i) {
    const std::string rec = "image record " + std::to_string(i);
    Image img;
    bool ok = r.Read(&img.image_id);
    for (double& q : img.qvec) ok = ok && r.Read(&q);
    for (double& t : img.tvec) ok = ok && r.Read(&t);
    ok = ok && r.Read(&img.camera_id);
    if (!ok) return Truncated(kFile, rec, r);
    if (!r.ReadCString(&img.name)) {
      return Status::Corruption(std::string(kFile) + ": " + rec + " (image_id " +
                                std::to_string(img.image_id) +
                                "): name has no terminating '\\0' before the end of the file");
    }
    uint64_t num_points = 0;
    if (!r.Read(&num_points)) return Truncated(kFile, rec, r);
    if (num_points > r.remaining() / kPoint2DBytes) {
      return BadCount(kFile, rec + " (image_id " + std::to_string(img.image_id) + ") point count",
                      num_points, r.remaining());
    }
    img.points2d.resize(num_points);
    for (uint64_t k = 0; k < num_points; ++k) {
      Point2D& p = img.points2d[k];
      if (!r.Read(&p.x) || !r.Read(&p.y) || !r.Read(&p.point3d_id)) {
        return Truncated(kFile, rec, r);
      }
      if (p.point3d_id < kInvalidPoint3DId) {
        return Status::Corruption(std::string(kFile) + ": image_id " +
                                  std::to_string(img.image_id) + " point " + std::to_string(k) +
                                  " has invalid point3D_id " + std::to_string(p.point3d_id));
      }
    }
    const uint32_t id = img.image_id;
    if (!images.emplace(id, std::move(img)).second) {
      return Status::Corruption(std::string(kFile) + ": duplicate image_id " + std::to_string(id));
    }
  }
  if (r.remaining() != 0) return TrailingBytes(kFile, r);
  return images;
}

Expected<std::map<int64_t, Point3D>> ParsePoints3DBin(const uint8_t* data, size_t size) {
  constexpr const char* kFile = "points3D.bin";
  ByteReader r(data, size);
  uint64_t count = 0;
  if (!r.Read(&count)) return Truncated(kFile, "point count", r);
  if (count > r.remaining() / kMinPoint3DBytes) {
    return BadCount(kFile, "point count", count, r.remaining());
  }
  std::map<int64_t, Point3D> points;
  for (uint64_t i = 0; i < count; ++i) {
    const std::string rec = "point record " + std::to_string(i);
    Point3D pt;
    uint64_t id = 0;
    bool ok = r.Read(&id);
    for (double& c : pt.xyz) ok = ok && r.Read(&c);
    for (uint8_t& c : pt.rgb) ok = ok && r.Read(&c);
    ok = ok && r.Read(&pt.error);
    uint64_t track_len = 0;
    ok = ok && r.Read(&track_len);
    if (!ok) return Truncated(kFile, rec, r);
    if (id > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
      return Status::Corruption(std::string(kFile) + ": " + rec + " has invalid point3D_id " +
                                std::to_string(id));
    }
    pt.point3d_id = static_cast<int64_t>(id);
    if (track_len > r.remaining() / kTrackElementBytes) {
      return BadCount(kFile, rec + " (point3D_id " + std::to_string(id) + ") track length",
                      track_len, r.remaining());
    }
    pt.track.resize(track_len);
    for (TrackElement& e : pt.track) {
      if (!r.Read(&e.image_id) || !r.Read(&e.point2d_idx)) return Truncated(kFile, rec, r);
    }
    if (!points.emplace(pt.point3d_id, std::move(pt)).second) {
      return Status::Corruption(std::string(kFile) + ": duplicate point3D_id " +
                                std::to_string(id));
    }
  }
  if (r.remaining() != 0) return TrailingBytes(kFile, r);
  return points;
}

// ---------------------------------------------------------------------------------------------
// Binary serializers
// ---------------------------------------------------------------------------------------------

std::string SerializeCamerasBin(const std::map<uint32_t, Camera>& cameras) {
  std::string out;
  Put<uint64_t>(&out, cameras.size());
  for (const auto& [id, cam] : cameras) {
    Put<uint32_t>(&out, cam.camera_id);
    Put<int32_t>(&out, static_cast<int32_t>(cam.model_id));
    Put<uint64_t>(&out, cam.width);
    Put<uint64_t>(&out, cam.height);
    for (double p : cam.params) Put<double>(&out, p);
  }
  return out;
}

std::string SerializeImagesBin(const std::map<uint32_t, Image>& images) {
  std::string out;
  Put<uint64_t>(&out, images.size());
  for (const auto& [id, img] : images) {
    Put<uint32_t>(&out, img.image_id);
    for (double q : img.qvec) Put<double>(&out, q);
    for (double t : img.tvec) Put<double>(&out, t);
    Put<uint32_t>(&out, img.camera_id);
    out.append(img.name);
    out.push_back('\0');
    Put<uint64_t>(&out, img.points2d.size());
    for (const Point2D& p : img.points2d) {
      Put<double>(&out, p.x);
      Put<double>(&out, p.y);
      Put<int64_t>(&out, p.point3d_id);
    }
  }
  return out;
}

std::string SerializePoints3DBin(const std::map<int64_t, Point3D>& points3d) {
  std::string out;
  Put<uint64_t>(&out, points3d.size());
  for (const auto& [id, pt] : points3d) {
    Put<uint64_t>(&out, static_cast<uint64_t>(pt.point3d_id));
    for (double c : pt.xyz) Put<double>(&out, c);
    for (uint8_t c : pt.rgb) Put<uint8_t>(&out, c);
    Put<double>(&out, pt.error);
    Put<uint64_t>(&out, pt.track.size());
    for (const TrackElement& e : pt.track) {
      Put<uint32_t>(&out, e.image_id);
      Put<uint32_t>(&out, e.point2d_idx);
    }
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Text parsers
// ---------------------------------------------------------------------------------------------

Expected<std::map<uint32_t, Camera>> ParseCamerasText(const std::string& text) {
  constexpr const char* kFile = "cameras.txt";
  std::map<uint32_t, Camera> cameras;
  const std::vector<std::string_view> lines = SplitLines(text);
  std::vector<std::string_view> tok;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (IsBlankOrComment(lines[i])) continue;
    const size_t line_no = i + 1;
    SplitWhitespace(lines[i], &tok);
    if (tok.size() < 4) {
      return LineError(kFile, line_no, "expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]");
    }
    Camera cam;
    if (!ParseUint32(tok[0], &cam.camera_id)) {
      return LineError(kFile, line_no, "bad CAMERA_ID '" + std::string(tok[0]) + "'");
    }
    Expected<CameraModelId> model = CameraModelIdFromName(std::string(tok[1]));
    if (!model.ok()) return LineError(kFile, line_no, model.status().message());
    cam.model_id = *model;
    if (!ParseUint64(tok[2], &cam.width) || !ParseUint64(tok[3], &cam.height)) {
      return LineError(kFile, line_no, "bad WIDTH or HEIGHT");
    }
    const size_t n = CameraModelNumParams(cam.model_id);
    if (tok.size() != 4 + n) {
      return LineError(kFile, line_no,
                       std::string(tok[1]) + " needs " + std::to_string(n) + " params, found " +
                           std::to_string(tok.size() - 4));
    }
    cam.params.resize(n);
    for (size_t k = 0; k < n; ++k) {
      if (!ParseDouble(tok[4 + k], &cam.params[k])) {
        return LineError(kFile, line_no, "bad param '" + std::string(tok[4 + k]) + "'");
      }
    }
    if (!cameras.emplace(cam.camera_id, cam).second) {
      return LineError(kFile, line_no, "duplicate CAMERA_ID " + std::string(tok[0]));
    }
  }
  return cameras;
}

Expected<std::map<uint32_t, Image>> ParseImagesText(const std::string& text) {
  constexpr const char* kFile = "images.txt";
  std::map<uint32_t, Image> images;
  const std::vector<std::string_view> lines = SplitLines(text);
  std::vector<std::string_view> tok;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (IsBlankOrComment(lines[i])) continue;
    const size_t line_no = i + 1;
    SplitWhitespace(lines[i], &tok);
    if (tok.size() != 10) {
      return LineError(kFile, line_no,
                       "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME (10 fields), found " +
                           std::to_string(tok.size()));
    }
    Image img;
    bool ok = ParseUint32(tok[0], &img.image_id);
    for (int k = 0; k < 4; ++k) ok = ok && ParseDouble(tok[1 + k], &img.qvec[k]);
    for (int k = 0; k < 3; ++k) ok = ok && ParseDouble(tok[5 + k], &img.tvec[k]);
    ok = ok && ParseUint32(tok[8], &img.camera_id);
    if (!ok) return LineError(kFile, line_no, "bad number in image line");
    img.name = tok[9];
    // As in COLMAP, the line after an image line is its POINTS2D line, even when empty.
    if (i + 1 >= lines.size()) {
      return LineError(kFile, line_no, "image " + std::string(tok[0]) + " has no POINTS2D line");
    }
    ++i;
    std::vector<std::string_view> pts;
    SplitWhitespace(lines[i], &pts);
    if (pts.size() % 3 != 0) {
      return LineError(kFile, i + 1, "POINTS2D needs triples (X Y POINT3D_ID)");
    }
    img.points2d.resize(pts.size() / 3);
    for (size_t k = 0; k < img.points2d.size(); ++k) {
      Point2D& p = img.points2d[k];
      if (!ParseDouble(pts[3 * k], &p.x) || !ParseDouble(pts[3 * k + 1], &p.y) ||
          !ParseInt64(pts[3 * k + 2], &p.point3d_id) || p.point3d_id < kInvalidPoint3DId) {
        return LineError(kFile, i + 1, "bad point " + std::to_string(k));
      }
    }
    const uint32_t id = img.image_id;
    if (!images.emplace(id, std::move(img)).second) {
      return LineError(kFile, line_no, "duplicate IMAGE_ID " + std::string(tok[0]));
    }
  }
  return images;
}

Expected<std::map<int64_t, Point3D>> ParsePoints3DText(const std::string& text) {
  constexpr const char* kFile = "points3D.txt";
  std::map<int64_t, Point3D> points;
  const std::vector<std::string_view> lines = SplitLines(text);
  std::vector<std::string_view> tok;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (IsBlankOrComment(lines[i])) continue;
    const size_t line_no = i + 1;
    SplitWhitespace(lines[i], &tok);
    if (tok.size() < 8 || (tok.size() - 8) % 2 != 0) {
      return LineError(kFile, line_no,
                       "expected POINT3D_ID X Y Z R G B ERROR TRACK[] (pairs), found " +
                           std::to_string(tok.size()) + " fields");
    }
    Point3D pt;
    bool ok = ParseInt64(tok[0], &pt.point3d_id) && pt.point3d_id >= 0;
    for (int k = 0; k < 3; ++k) ok = ok && ParseDouble(tok[1 + k], &pt.xyz[k]);
    for (int k = 0; k < 3; ++k) {
      uint64_t c = 0;
      ok = ok && ParseUint64(tok[4 + k], &c) && c <= 255;
      pt.rgb[k] = static_cast<uint8_t>(c);
    }
    ok = ok && ParseDouble(tok[7], &pt.error);
    if (!ok) return LineError(kFile, line_no, "bad number in point line");
    pt.track.resize((tok.size() - 8) / 2);
    for (size_t k = 0; k < pt.track.size(); ++k) {
      if (!ParseUint32(tok[8 + 2 * k], &pt.track[k].image_id) ||
          !ParseUint32(tok[9 + 2 * k], &pt.track[k].point2d_idx)) {
        return LineError(kFile, line_no, "bad track element " + std::to_string(k));
      }
    }
    const int64_t id = pt.point3d_id;
    if (!points.emplace(id, std::move(pt)).second) {
      return LineError(kFile, line_no, "duplicate POINT3D_ID " + std::string(tok[0]));
    }
  }
  return points;
}

// ---------------------------------------------------------------------------------------------
// Text serializers (the layout of COLMAP 3.8's Reconstruction::Write*Text)
// ---------------------------------------------------------------------------------------------

std::string SerializeCamerasText(const std::map<uint32_t, Camera>& cameras) {
  std::string out;
  out += "# Camera list with one line of data per camera:\n";
  out += "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n";
  out += "# Number of cameras: " + std::to_string(cameras.size()) + "\n";
  for (const auto& [id, cam] : cameras) {
    out += std::to_string(cam.camera_id) + " " + CameraModelName(cam.model_id) + " " +
           std::to_string(cam.width) + " " + std::to_string(cam.height);
    for (double p : cam.params) {
      out += ' ';
      AppendDouble(&out, p);
    }
    out += '\n';
  }
  return out;
}

std::string SerializeImagesText(const std::map<uint32_t, Image>& images) {
  size_t num_obs = 0;
  for (const auto& [id, img] : images) {
    for (const Point2D& p : img.points2d) num_obs += p.has_point3d() ? 1 : 0;
  }
  std::string out;
  out += "# Image list with two lines of data per image:\n";
  out += "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n";
  out += "#   POINTS2D[] as (X, Y, POINT3D_ID)\n";
  out += "# Number of images: " + std::to_string(images.size()) + ", mean observations per image: ";
  AppendDouble(&out, images.empty() ? 0.0 : static_cast<double>(num_obs) / images.size());
  out += '\n';
  for (const auto& [id, img] : images) {
    AppendInt(&out, img.image_id);
    for (double q : img.qvec) {
      out += ' ';
      AppendDouble(&out, q);
    }
    for (double t : img.tvec) {
      out += ' ';
      AppendDouble(&out, t);
    }
    out += ' ' + std::to_string(img.camera_id) + ' ' + img.name + '\n';
    bool first = true;
    for (const Point2D& p : img.points2d) {
      if (!first) out += ' ';
      first = false;
      AppendDouble(&out, p.x);
      out += ' ';
      AppendDouble(&out, p.y);
      out += ' ';
      AppendInt(&out, p.point3d_id);
    }
    out += '\n';
  }
  return out;
}

std::string SerializePoints3DText(const std::map<int64_t, Point3D>& points3d) {
  size_t track_sum = 0;
  for (const auto& [id, pt] : points3d) track_sum += pt.track.size();
  std::string out;
  out += "# 3D point list with one line of data per point:\n";
  out += "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n";
  out += "# Number of points: " + std::to_string(points3d.size()) + ", mean track length: ";
  AppendDouble(&out, points3d.empty() ? 0.0 : static_cast<double>(track_sum) / points3d.size());
  out += '\n';
  for (const auto& [id, pt] : points3d) {
    AppendInt(&out, pt.point3d_id);
    for (double c : pt.xyz) {
      out += ' ';
      AppendDouble(&out, c);
    }
    for (uint8_t c : pt.rgb) {
      out += ' ';
      AppendInt(&out, static_cast<unsigned>(c));
    }
    out += ' ';
    AppendDouble(&out, pt.error);
    for (const TrackElement& e : pt.track) {
      out += ' ';
      AppendInt(&out, e.image_id);
      out += ' ';
      AppendInt(&out, e.point2d_idx);
    }
    out += '\n';
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

Status ValidateReconstruction(const Reconstruction& rec) {
  for (const auto& [id, cam] : rec.cameras) {
    if (id != cam.camera_id) {
      return Status::Corruption("camera map key " + std::to_string(id) + " != camera_id " +
                                std::to_string(cam.camera_id));
    }
    if (!IsValidCameraModelId(static_cast<int32_t>(cam.model_id))) {
      return Status::Corruption("camera " + std::to_string(id) + " has an unknown model id");
    }
    if (cam.params.size() != static_cast<size_t>(CameraModelNumParams(cam.model_id))) {
      return Status::Corruption("camera " + std::to_string(id) + " (" +
                                CameraModelName(cam.model_id) + ") has " +
                                std::to_string(cam.params.size()) + " params, the model needs " +
                                std::to_string(CameraModelNumParams(cam.model_id)));
    }
  }
  // Observations per point, to compare with the track lengths.
  std::unordered_map<int64_t, size_t> observations;
  observations.reserve(rec.points3d.size());
  for (const auto& [id, img] : rec.images) {
    if (id != img.image_id) {
      return Status::Corruption("image map key " + std::to_string(id) + " != image_id " +
                                std::to_string(img.image_id));
    }
    if (rec.cameras.count(img.camera_id) == 0) {
      return Status::Corruption("image " + std::to_string(id) + " ('" + img.name +
                                "') refers to missing camera " + std::to_string(img.camera_id));
    }
    for (size_t k = 0; k < img.points2d.size(); ++k) {
      const int64_t pid = img.points2d[k].point3d_id;
      if (pid == kInvalidPoint3DId) continue;
      if (rec.points3d.count(pid) == 0) {
        return Status::Corruption("image " + std::to_string(id) + " point2D " + std::to_string(k) +
                                  " refers to missing point3D " + std::to_string(pid));
      }
      ++observations[pid];
    }
  }
  for (const auto& [id, pt] : rec.points3d) {
    if (id != pt.point3d_id || id < 0) {
      return Status::Corruption("point map key " + std::to_string(id) + " != point3d_id " +
                                std::to_string(pt.point3d_id));
    }
    for (const TrackElement& e : pt.track) {
      auto it = rec.images.find(e.image_id);
      if (it == rec.images.end()) {
        return Status::Corruption("point3D " + std::to_string(id) +
                                  " track refers to missing image " + std::to_string(e.image_id));
      }
      if (e.point2d_idx >= it->second.points2d.size()) {
        return Status::Corruption("point3D " + std::to_string(id) + " track refers to point2D " +
                                  std::to_string(e.point2d_idx) + " of image " +
                                  std::to_string(e.image_id) + ", which has only " +
                                  std::to_string(it->second.points2d.size()));
      }
      if (it->second.points2d[e.point2d_idx].point3d_id != id) {
        return Status::Corruption(
            "point3D " + std::to_string(id) + " track element (" + std::to_string(e.image_id) +
            ", " + std::to_string(e.point2d_idx) + ") does not refer back to the point");
      }
    }
    auto obs = observations.find(id);
    const size_t n = obs == observations.end() ? 0 : obs->second;
    if (n != pt.track.size()) {
      return Status::Corruption("point3D " + std::to_string(id) + " has track length " +
                                std::to_string(pt.track.size()) + " but " + std::to_string(n) +
                                " 2-D points refer to it");
    }
  }
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------------
// Files
// ---------------------------------------------------------------------------------------------

namespace {

template <typename Map>
Expected<Map> ReadBinaryFile(const std::string& path,
                             Expected<Map> (*parse)(const uint8_t*, size_t)) {
  if (!PathExists(path)) return Status::NotFound(path + ": no such file");
  HELIMAP_ASSIGN_OR_RETURN(MappedFile file, MappedFile::Open(path));
  Expected<Map> parsed = parse(file.data(), file.size());
  if (!parsed.ok()) return parsed.status().WithContext(path);
  return parsed;
}

template <typename Map>
Expected<Map> ReadTextFile(const std::string& path, Expected<Map> (*parse)(const std::string&)) {
  if (!PathExists(path)) return Status::NotFound(path + ": no such file");
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(path));
  Expected<Map> parsed = parse(text);
  if (!parsed.ok()) return parsed.status().WithContext(path);
  return parsed;
}

Status CheckWritable(const Reconstruction& rec, bool text) {
  Status valid = ValidateReconstruction(rec);
  if (!valid.ok()) return Status::InvalidArgument("model is inconsistent: " + valid.message());
  for (const auto& [id, img] : rec.images) {
    if (img.name.find('\0') != std::string::npos) {
      return Status::InvalidArgument("image " + std::to_string(id) + " name contains '\\0'");
    }
    if (text) {
      if (img.name.empty()) {
        return Status::InvalidArgument("image " + std::to_string(id) +
                                       " has an empty name, which the text format cannot hold");
      }
      for (char c : img.name) {
        if (std::isspace(static_cast<unsigned char>(c))) {
          return Status::InvalidArgument("image " + std::to_string(id) + " name '" + img.name +
                                         "' contains whitespace, which COLMAP's text format "
                                         "cannot hold; use the binary model");
        }
      }
    }
  }
  return Status::Ok();
}

}  // namespace

Expected<Reconstruction> ReadBinaryModel(const std::string& dir) {
  Reconstruction rec;
  HELIMAP_ASSIGN_OR_RETURN(rec.cameras, ReadBinaryFile(dir + "/cameras.bin", &ParseCamerasBin));
  HELIMAP_ASSIGN_OR_RETURN(rec.images, ReadBinaryFile(dir + "/images.bin", &ParseImagesBin));
  HELIMAP_ASSIGN_OR_RETURN(rec.points3d, ReadBinaryFile(dir + "/points3D.bin", &ParsePoints3DBin));
  Status valid = ValidateReconstruction(rec);
  if (!valid.ok()) return valid.WithContext(dir);
  return rec;
}

Status WriteBinaryModel(const Reconstruction& rec, const std::string& dir) {
  HELIMAP_RETURN_IF_ERROR(CheckWritable(rec, /*text=*/false).WithContext(dir));
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(dir));
  HELIMAP_RETURN_IF_ERROR(
      WriteFileAtomically(dir + "/cameras.bin", SerializeCamerasBin(rec.cameras)));
  HELIMAP_RETURN_IF_ERROR(WriteFileAtomically(dir + "/images.bin", SerializeImagesBin(rec.images)));
  HELIMAP_RETURN_IF_ERROR(
      WriteFileAtomically(dir + "/points3D.bin", SerializePoints3DBin(rec.points3d)));
  return Status::Ok();
}

Expected<Reconstruction> ReadTextModel(const std::string& dir) {
  Reconstruction rec;
  HELIMAP_ASSIGN_OR_RETURN(rec.cameras, ReadTextFile(dir + "/cameras.txt", &ParseCamerasText));
  HELIMAP_ASSIGN_OR_RETURN(rec.images, ReadTextFile(dir + "/images.txt", &ParseImagesText));
  HELIMAP_ASSIGN_OR_RETURN(rec.points3d, ReadTextFile(dir + "/points3D.txt", &ParsePoints3DText));
  Status valid = ValidateReconstruction(rec);
  if (!valid.ok()) return valid.WithContext(dir);
  return rec;
}

Status WriteTextModel(const Reconstruction& rec, const std::string& dir) {
  HELIMAP_RETURN_IF_ERROR(CheckWritable(rec, /*text=*/true).WithContext(dir));
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(dir));
  HELIMAP_RETURN_IF_ERROR(
      WriteFileAtomically(dir + "/cameras.txt", SerializeCamerasText(rec.cameras)));
  HELIMAP_RETURN_IF_ERROR(
      WriteFileAtomically(dir + "/images.txt", SerializeImagesText(rec.images)));
  HELIMAP_RETURN_IF_ERROR(
      WriteFileAtomically(dir + "/points3D.txt", SerializePoints3DText(rec.points3d)));
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------------

std::array<double, 9> RotationMatrixFromQuaternion(const std::array<double, 4>& qvec) {
  const double n =
      std::sqrt(qvec[0] * qvec[0] + qvec[1] * qvec[1] + qvec[2] * qvec[2] + qvec[3] * qvec[3]);
  if (!(n > 0.0)) return {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const double w = qvec[0] / n, x = qvec[1] / n, y = qvec[2] / n, z = qvec[3] / n;
  return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
          2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}

std::array<double, 3> ImageCentre(const Image& image) {
  const std::array<double, 9> r = RotationMatrixFromQuaternion(image.qvec);
  const std::array<double, 3>& t = image.tvec;
  // -R^T t: column k of R dotted with t.
  return {-(r[0] * t[0] + r[3] * t[1] + r[6] * t[2]), -(r[1] * t[0] + r[4] * t[1] + r[7] * t[2]),
          -(r[2] * t[0] + r[5] * t[1] + r[8] * t[2])};
}

double MeanReprojectionError(const Reconstruction& rec) {
  double sum = 0.0;
  size_t n = 0;
  for (const auto& [id, pt] : rec.points3d) {
    if (pt.error >= 0.0) {
      sum += pt.error;
      ++n;
    }
  }
  return n == 0 ? 0.0 : sum / n;
}

size_t NumRegisteredImages(const Reconstruction& rec) { return rec.images.size(); }

size_t NumObservations(const Reconstruction& rec) {
  size_t n = 0;
  for (const auto& [id, pt] : rec.points3d) n += pt.track.size();
  return n;
}

double MeanTrackLength(const Reconstruction& rec) {
  return rec.points3d.empty() ? 0.0
                              : static_cast<double>(NumObservations(rec)) / rec.points3d.size();
}

}  // namespace helimap::colmap
