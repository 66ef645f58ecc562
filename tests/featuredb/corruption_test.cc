// Corruption and truncation: every changed byte is detected by VerifyAll(), and neither opening
// nor reading a damaged package ever crashes, even when the damage comes with valid checksums
// (run under ASan+UBSan with -DHELIMAP_SANITIZE=ON).
#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <string>

#include "base/checksum.h"
#include "featuredb/format.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "test_package.h"

namespace helimap {
namespace featuredb {
namespace {

std::string SmallPackage() {
  WriteOptions o;
  o.package_id = "fedcba9876543210fedcba9876543210";
  o.creation_time_unix_s = 1;
  auto bytes = SerializePackage(testing::MakeTestPackage(3, 5, 4), o);
  EXPECT_TRUE(bytes.ok());
  return *bytes;
}

// Opens `bytes`, verifies everything, and exercises every accessor with checksums off (so that
// only the structural checks stand between a bad offset and memory). Returns VerifyAll()'s status.
Status OpenVerifyAndTouch(const std::string& bytes) {
  PackageReader::Options fast;
  fast.verify_checksums = false;
  auto r = PackageReader::OpenBuffer(bytes, "bad.hmap", fast);
  if (!r.ok()) return r.status();
  for (size_t i = 0; i < r->num_images(); ++i) {
    auto image = r->Image(i);
    if (image.ok()) {
      volatile float sink = 0;
      for (const Keypoint& k : image->keypoints) sink = sink + k.x;
      for (size_t b = 0; b < image->descriptors.rows * image->descriptors.row_bytes; ++b) {
        sink = sink + image->descriptors.data[b];
      }
      for (char c : image->name) sink = sink + c;
    }
  }
  if (auto lm = r->Landmarks(); lm.ok()) {
    for (size_t i = 0; i < lm->size(); ++i) {
      if (auto t = r->LandmarkTrack(i); t.ok()) {
        volatile uint32_t sink = 0;
        for (const TrackElement& e : *t) sink = sink + e.image_id;
      }
    }
  }
  for (size_t i = 0; i < r->num_tiles(); ++i) {
    if (auto t = r->Tile(i); t.ok()) {
      volatile uint32_t sink = 0;
      for (uint32_t v : t->landmark_indices) sink = sink + v;
      for (uint32_t v : t->image_ids) sink = sink + v;
      for (uint8_t v : t->index_blob) sink = sink + v;
      for (uint8_t v : t->ortho_patch) sink = sink + v;
    }
  }
  (void)r->Elevation();
  (void)r->ReadAll();
  return r->VerifyAll();
}

TEST(FeaturedbCorruption, IntactPackageVerifies) {
  EXPECT_TRUE(OpenVerifyAndTouch(SmallPackage()).ok());
}

TEST(FeaturedbCorruption, EveryFlippedByteIsDetected) {
  const std::string good = SmallPackage();
  ASSERT_GT(good.size(), 1000u);
  for (size_t i = 0; i < good.size(); ++i) {
    for (uint8_t mask : {uint8_t{0x01}, uint8_t{0x80}}) {
      std::string bad = good;
      bad[i] = static_cast<char>(bad[i] ^ mask);
      Status s = OpenVerifyAndTouch(bad);
      ASSERT_FALSE(s.ok()) << "flipping byte " << i << " mask " << int(mask) << " went unnoticed";
      ASSERT_TRUE(s.code() == StatusCode::kCorruption || s.code() == StatusCode::kUnsupported)
          << s.ToString();
      ASSERT_NE(s.message().find("bad.hmap"), std::string::npos) << s.ToString();
    }
  }
}

TEST(FeaturedbCorruption, ErrorsNameTheSection) {
  const std::string good = SmallPackage();
  auto reader = PackageReader::OpenBuffer(good, "x.hmap", PackageReader::Options());
  ASSERT_TRUE(reader.ok());
  for (const SectionInfo& info : reader->sections()) {
    if (info.size == 0) continue;
    std::string bad = good;
    bad[info.offset + info.size / 2] ^= 0x10;
    auto r = PackageReader::OpenBuffer(bad, "x.hmap", PackageReader::Options());
    const Status s = r.ok() ? r->VerifyAll() : r.status();
    ASSERT_FALSE(s.ok()) << info.name;
    EXPECT_NE(s.message().find("section " + info.name), std::string::npos) << s.ToString();
  }
}

TEST(FeaturedbCorruption, LazyAccessorsCatchDamageInTheirSection) {
  const std::string good = SmallPackage();
  auto reader = PackageReader::OpenBuffer(good, "x.hmap", PackageReader::Options());
  ASSERT_TRUE(reader.ok());
  uint64_t lmks_offset = 0;
  for (const SectionInfo& info : reader->sections()) {
    if (info.name == "LMKS") lmks_offset = info.offset;
  }
  std::string bad = good;
  bad[lmks_offset + 9] ^= 1;
  auto r = PackageReader::OpenBuffer(bad, "x.hmap", PackageReader::Options());
  ASSERT_TRUE(r.ok()) << "Open() must not read the landmark section";
  EXPECT_TRUE(r->Tile(0).ok());
  auto lm = r->Landmarks();
  ASSERT_FALSE(lm.ok());
  EXPECT_NE(lm.status().message().find("LMKS"), std::string::npos);
  // The verdict is cached, not re-derived as OK.
  EXPECT_FALSE(r->Landmarks().ok());
}

TEST(FeaturedbCorruption, EveryTruncationIsDetected) {
  const std::string good = SmallPackage();
  for (size_t n = 0; n < good.size(); ++n) {
    Status s = OpenVerifyAndTouch(good.substr(0, n));
    ASSERT_EQ(s.code(), StatusCode::kCorruption) << "truncated at " << n;
  }
  // And appended bytes.
  EXPECT_EQ(OpenVerifyAndTouch(good + std::string(64, '\0')).code(), StatusCode::kCorruption);
}

TEST(FeaturedbCorruption, ResealedMutationsNeverCrash) {
  // Valid checksums over invalid structure: offsets, counts and sizes must be checked against the
  // file. Every byte of the header and table, and a dense sample of the rest, with random values.
  const std::string good = SmallPackage();
  format::FileHeader h;
  std::memcpy(&h, good.data(), sizeof(h));
  std::mt19937 rng(42);
  int rejected = 0, total = 0;
  for (size_t i = 0; i < good.size(); ++i) {
    const bool metadata_byte = i < sizeof(h) || i >= h.section_table_offset;
    if (!metadata_byte && i % 3 != 0) continue;
    for (int trial = 0; trial < (metadata_byte ? 4 : 1); ++trial) {
      std::string bad = good;
      bad[i] = static_cast<char>(trial == 0 ? 0xff : rng());
      if (bad[i] == good[i]) continue;
      testing::Reseal(&bad);
      ++total;
      if (!OpenVerifyAndTouch(bad).ok()) ++rejected;
    }
  }
  // Most structural mutations must be rejected; the rest changed payload values only.
  EXPECT_GT(rejected, total / 4) << rejected << " of " << total;
}

TEST(FeaturedbCorruption, ResealedRecordFieldsAreRangeChecked) {
  // Targeted: huge counts and offsets in records, with checksums fixed up.
  const std::string good = SmallPackage();
  auto reader = PackageReader::OpenBuffer(good, "x.hmap", PackageReader::Options());
  ASSERT_TRUE(reader.ok());
  for (const SectionInfo& info : reader->sections()) {
    if (info.name != "IMGS" && info.name != "LMKS" && info.name != "TILE") continue;
    for (uint64_t at = 0; at + 8 <= info.size; at += 4) {
      for (uint64_t value : {~uint64_t{0}, uint64_t{1} << 40, uint64_t{0x7fffffff}}) {
        std::string bad = good;
        std::memcpy(&bad[info.offset + at], &value, 8);
        testing::Reseal(&bad);
        (void)OpenVerifyAndTouch(bad);  // Must return, never crash or read out of bounds.
      }
    }
  }
}

}  // namespace
}  // namespace featuredb
}  // namespace helimap
