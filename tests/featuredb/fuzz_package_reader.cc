// libFuzzer target for the .hmap package reader (docs/fuzzing.md). The first input byte picks a
// mode, so that the fuzzer reaches the structural checks behind the checksums without a corpus:
//   0: the rest is a package file, read with checksum verification on;
//   1: the rest is a package file whose checksums are recomputed first, read with verification
//      off (only the structural checks guard memory);
//   2: the rest is a list of 5-byte edits (uint32 offset, uint8 xor) applied to a small valid
//      built-in package, which is then resealed and read with verification off.
// Every accessor is exercised; any crash, sanitizer report or unbounded allocation is a bug.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>

#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "test_package.h"

namespace {

using namespace helimap::featuredb;  // NOLINT

void Exercise(std::string bytes, bool verify) {
  PackageReader::Options options;
  options.verify_checksums = verify;
  auto reader = PackageReader::OpenBuffer(std::move(bytes), "fuzz.hmap", options);
  if (!reader.ok()) return;
  uint64_t sink = 0;
  for (size_t i = 0; i < reader->num_images(); ++i) {
    auto image = reader->Image(i);
    if (!image.ok()) continue;
    for (const Keypoint& k : image->keypoints) sink += static_cast<uint64_t>(k.landmark_id);
    const size_t n = image->descriptors.rows * image->descriptors.row_bytes;
    if (n > 0) sink += image->descriptors.data[n - 1];
    if (!image->name.empty()) sink += static_cast<uint8_t>(image->name.back());
  }
  if (auto lm = reader->Landmarks(); lm.ok()) {
    for (size_t i = 0; i < lm->size(); ++i) {
      sink += (*lm)[i].landmark_id;
      if (auto t = reader->LandmarkTrack(i); t.ok() && !t->empty())
        sink += (*t)[t->size() - 1].image_id;
    }
  }
  if (auto rows = reader->LandmarkDescriptors(); rows.ok() && rows->rows > 0) {
    sink += rows->Row(rows->rows - 1)[rows->row_bytes - 1];
  }
  for (size_t i = 0; i < reader->num_tiles(); ++i) {
    auto t = reader->Tile(i);
    if (!t.ok()) continue;
    for (uint32_t v : t->landmark_indices) sink += v;
    for (uint32_t v : t->image_ids) sink += v;
    if (!t->index_blob.empty()) sink += t->index_blob[t->index_blob.size() - 1];
    if (!t->ortho_patch.empty()) sink += t->ortho_patch[t->ortho_patch.size() - 1];
  }
  (void)reader->Elevation();
  (void)reader->ReadAll();
  (void)reader->VerifyAll();
  volatile uint64_t keep = sink;
  (void)keep;
}

const std::string& BuiltInPackage() {
  static const std::string bytes = [] {
    WriteOptions o;
    o.package_id = "0123456789abcdef0123456789abcdef";
    o.creation_time_unix_s = 0;
    return *SerializePackage(testing::MakeTestPackage(3, 5, 4), o);
  }();
  return bytes;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const int mode = data[0] % 3;
  std::string rest(reinterpret_cast<const char*>(data + 1), size - 1);
  if (mode == 0) {
    Exercise(std::move(rest), true);
  } else if (mode == 1) {
    testing::Reseal(&rest);
    Exercise(std::move(rest), false);
  } else {
    std::string bytes = BuiltInPackage();
    for (size_t i = 0; i + 5 <= rest.size(); i += 5) {
      uint32_t offset;
      std::memcpy(&offset, rest.data() + i, 4);
      bytes[offset % bytes.size()] ^= rest[i + 4];
    }
    testing::Reseal(&bytes);
    Exercise(std::move(bytes), false);
  }
  return 0;
}
