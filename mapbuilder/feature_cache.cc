#include "mapbuilder/feature_cache.h"

#include <cstring>

#include "base/checksum.h"
#include "base/file_util.h"

namespace helimap {
namespace mapbuilder {
namespace {

constexpr char kMagic[8] = {'H', 'M', 'B', 'F', 'E', 'A', 'T', '1'};
constexpr uint32_t kVersion = 1;
constexpr size_t kHeaderSize = 8 + 4 * 6 + 8;
constexpr size_t kKeypointSize = 7 * 4;

template <typename T>
void Put(std::string* s, T v) {
  s->append(reinterpret_cast<const char*>(&v), sizeof(T));
}
template <typename T>
T Get(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}

}  // namespace

Status WriteFeatureFile(const std::string& path, const features::ImageFeatures& f) {
  const size_t n = f.keypoints.size();
  const size_t row_bytes = static_cast<size_t>(f.info.bytes_per_row);
  if (n > 0 && (f.descriptors.rows != static_cast<int>(n) ||
                f.descriptors.cols * static_cast<int>(f.descriptors.elemSize()) !=
                    static_cast<int>(row_bytes))) {
    return Status::Internal(path + ": descriptor matrix does not match the keypoints");
  }
  std::string body;
  body.reserve(n * (kKeypointSize + row_bytes));
  for (const cv::KeyPoint& k : f.keypoints) {
    Put<float>(&body, k.pt.x);
    Put<float>(&body, k.pt.y);
    Put<float>(&body, k.size);
    Put<float>(&body, k.angle);
    Put<float>(&body, k.response);
    Put<int32_t>(&body, k.octave);
    Put<int32_t>(&body, k.class_id);
  }
  for (size_t i = 0; i < n; ++i) {
    body.append(reinterpret_cast<const char*>(f.descriptors.ptr(static_cast<int>(i))), row_bytes);
  }
  std::string out(kMagic, 8);
  Put<uint32_t>(&out, kVersion);
  Put<uint32_t>(&out, static_cast<uint32_t>(n));
  Put<uint32_t>(&out, static_cast<uint32_t>(f.info.type));
  Put<uint32_t>(&out, static_cast<uint32_t>(f.info.dim));
  Put<uint32_t>(&out, static_cast<uint32_t>(row_bytes));
  Put<uint32_t>(&out, static_cast<uint32_t>(f.info.mat_cols));
  Put<uint64_t>(&out, Xxh3_64(body.data(), body.size()));
  out += body;
  return WriteFileAtomically(path, out);
}

Expected<features::ImageFeatures> ReadFeatureFile(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(const std::string data, ReadFileToString(path));
  if (data.size() < kHeaderSize || std::memcmp(data.data(), kMagic, 8) != 0) {
    return Status::Corruption(path + ": not a map-builder feature file (bad magic or truncated)");
  }
  const char* p = data.data() + 8;
  if (Get<uint32_t>(p) != kVersion) {
    return Status::Corruption(path + ": unsupported feature file version");
  }
  const uint64_t n = Get<uint32_t>(p + 4);
  const uint32_t type = Get<uint32_t>(p + 8);
  const uint32_t dim = Get<uint32_t>(p + 12);
  const uint64_t row_bytes = Get<uint32_t>(p + 16);
  const uint32_t mat_cols = Get<uint32_t>(p + 20);
  const uint64_t checksum = Get<uint64_t>(p + 24);
  if (type > 2 || row_bytes == 0 || row_bytes > 65536 || mat_cols == 0) {
    return Status::Corruption(path + ": bad descriptor shape in header");
  }
  const uint64_t body = data.size() - kHeaderSize;
  if (body != n * (kKeypointSize + row_bytes)) {
    return Status::Corruption(path + ": size does not match its keypoint count (truncated?)");
  }
  if (Xxh3_64(data.data() + kHeaderSize, body) != checksum) {
    return Status::Corruption(path + ": checksum mismatch");
  }
  features::ImageFeatures f;
  f.info.type = static_cast<features::DescriptorType>(type);
  f.info.dim = static_cast<int>(dim);
  f.info.bytes_per_row = static_cast<int>(row_bytes);
  f.info.mat_cols = static_cast<int>(mat_cols);
  const int cv_type = features::DescriptorMatType(f.info.type);
  if (static_cast<uint64_t>(mat_cols) * CV_ELEM_SIZE(cv_type) != row_bytes) {
    return Status::Corruption(path + ": descriptor columns do not match the row size");
  }
  const char* k = data.data() + kHeaderSize;
  f.keypoints.resize(n);
  for (uint64_t i = 0; i < n; ++i, k += kKeypointSize) {
    cv::KeyPoint& kp = f.keypoints[i];
    kp.pt.x = Get<float>(k);
    kp.pt.y = Get<float>(k + 4);
    kp.size = Get<float>(k + 8);
    kp.angle = Get<float>(k + 12);
    kp.response = Get<float>(k + 16);
    kp.octave = Get<int32_t>(k + 20);
    kp.class_id = Get<int32_t>(k + 24);
  }
  f.descriptors.create(static_cast<int>(n), static_cast<int>(mat_cols), cv_type);
  if (n > 0) std::memcpy(f.descriptors.data, k, n * row_bytes);
  return f;
}

}  // namespace mapbuilder
}  // namespace helimap
