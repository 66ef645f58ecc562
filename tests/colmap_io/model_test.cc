// Unit tests of the COLMAP model readers/writers: round trips, every truncation, malformed input,
// validation and helpers. No colmap binary needed (see model_colmap_test.cc for that).
#include "colmap_io/model.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include "base/file_util.h"
#include "tests/colmap_io/test_util.h"

namespace helimap::colmap {
namespace {

using testing::MakeSyntheticReconstruction;
using testing::ScratchDir;

const uint8_t* Bytes(const std::string& s) { return reinterpret_cast<const uint8_t*>(s.data()); }

template <typename T>
void PutRaw(std::string* out, T v) {
  char buf[sizeof(T)];
  std::memcpy(buf, &v, sizeof(T));
  out->append(buf, sizeof(T));
}

TEST(ColmapModel, CameraModelTable) {
  const int expected_params[kNumCameraModels] = {3, 4, 4, 5, 8, 8, 12, 5, 4, 5, 12};
  const char* expected_names[kNumCameraModels] = {"SIMPLE_PINHOLE",
                                                  "PINHOLE",
                                                  "SIMPLE_RADIAL",
                                                  "RADIAL",
                                                  "OPENCV",
                                                  "OPENCV_FISHEYE",
                                                  "FULL_OPENCV",
                                                  "FOV",
                                                  "SIMPLE_RADIAL_FISHEYE",
                                                  "RADIAL_FISHEYE",
                                                  "THIN_PRISM_FISHEYE"};
  for (int i = 0; i < kNumCameraModels; ++i) {
    const auto id = static_cast<CameraModelId>(i);
    EXPECT_TRUE(IsValidCameraModelId(i));
    EXPECT_EQ(CameraModelNumParams(id), expected_params[i]) << i;
    EXPECT_STREQ(CameraModelName(id), expected_names[i]);
    auto back = CameraModelIdFromName(expected_names[i]);
    ASSERT_TRUE(back.ok());
    EXPECT_EQ(*back, id);
  }
  EXPECT_FALSE(IsValidCameraModelId(-1));
  EXPECT_FALSE(IsValidCameraModelId(11));
  EXPECT_EQ(CameraModelNumParams(static_cast<CameraModelId>(11)), 0);
  EXPECT_STREQ(CameraModelName(static_cast<CameraModelId>(42)), "UNKNOWN");
  EXPECT_EQ(CameraModelIdFromName("opencv").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(static_cast<int>(CameraModelId::kOpenCv), 4);
  EXPECT_EQ(static_cast<int>(CameraModelId::kThinPrismFisheye), 10);
}

TEST(ColmapModel, SyntheticReconstructionIsValid) {
  const Reconstruction rec = MakeSyntheticReconstruction(3, 6, 40);
  EXPECT_TRUE(ValidateReconstruction(rec).ok()) << ValidateReconstruction(rec).ToString();
  EXPECT_EQ(rec.images.size(), 6u);
  EXPECT_EQ(rec.points3d.size(), 40u);
}

TEST(ColmapModel, BinaryLayoutMatchesReference) {
  // One SIMPLE_PINHOLE camera, hand-encoded as docs/colmap_io.md describes cameras.bin.
  std::string expected;
  PutRaw<uint64_t>(&expected, 1);
  PutRaw<uint32_t>(&expected, 5);
  PutRaw<int32_t>(&expected, 0);
  PutRaw<uint64_t>(&expected, 640);
  PutRaw<uint64_t>(&expected, 480);
  PutRaw<double>(&expected, 500.0);
  PutRaw<double>(&expected, 320.0);
  PutRaw<double>(&expected, 240.0);
  std::map<uint32_t, Camera> cams;
  cams[5] = Camera{5, CameraModelId::kSimplePinhole, 640, 480, {500.0, 320.0, 240.0}};
  EXPECT_EQ(SerializeCamerasBin(cams), expected);

  // One image with two points, the second observing point 9.
  std::string img;
  PutRaw<uint64_t>(&img, 1);
  PutRaw<uint32_t>(&img, 3);
  for (double v : {1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0}) PutRaw<double>(&img, v);
  PutRaw<uint32_t>(&img, 5);
  img += std::string("a.png") + '\0';
  PutRaw<uint64_t>(&img, 2);
  PutRaw<double>(&img, 1.5);
  PutRaw<double>(&img, 2.5);
  PutRaw<int64_t>(&img, -1);
  PutRaw<double>(&img, 3.5);
  PutRaw<double>(&img, 4.5);
  PutRaw<int64_t>(&img, 9);
  auto images = ParseImagesBin(Bytes(img), img.size());
  ASSERT_TRUE(images.ok()) << images.status().ToString();
  ASSERT_EQ(images->size(), 1u);
  const Image& im = images->at(3);
  EXPECT_EQ(im.name, "a.png");
  EXPECT_EQ(im.camera_id, 5u);
  EXPECT_EQ(im.tvec[2], 3.0);
  ASSERT_EQ(im.points2d.size(), 2u);
  EXPECT_FALSE(im.points2d[0].has_point3d());
  EXPECT_EQ(im.points2d[1].point3d_id, 9);
  EXPECT_EQ(SerializeImagesBin(*images), img);
}

TEST(ColmapModel, BinaryRoundTripInMemoryIsByteIdentical) {
  const Reconstruction rec = MakeSyntheticReconstruction(4, 7, 60);
  const std::string cams = SerializeCamerasBin(rec.cameras);
  const std::string imgs = SerializeImagesBin(rec.images);
  const std::string pts = SerializePoints3DBin(rec.points3d);
  auto c = ParseCamerasBin(Bytes(cams), cams.size());
  auto i = ParseImagesBin(Bytes(imgs), imgs.size());
  auto p = ParsePoints3DBin(Bytes(pts), pts.size());
  ASSERT_TRUE(c.ok() && i.ok() && p.ok());
  EXPECT_EQ(*c, rec.cameras);
  EXPECT_EQ(*i, rec.images);
  EXPECT_EQ(*p, rec.points3d);
  EXPECT_EQ(SerializeCamerasBin(*c), cams);
  EXPECT_EQ(SerializeImagesBin(*i), imgs);
  EXPECT_EQ(SerializePoints3DBin(*p), pts);
}

TEST(ColmapModel, TextRoundTripInMemoryIsExact) {
  const Reconstruction rec = MakeSyntheticReconstruction(4, 7, 60);
  auto c = ParseCamerasText(SerializeCamerasText(rec.cameras));
  auto i = ParseImagesText(SerializeImagesText(rec.images));
  auto p = ParsePoints3DText(SerializePoints3DText(rec.points3d));
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  ASSERT_TRUE(i.ok()) << i.status().ToString();
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  EXPECT_EQ(*c, rec.cameras);
  EXPECT_EQ(*i, rec.images);
  EXPECT_EQ(*p, rec.points3d);
}

TEST(ColmapModel, FileRoundTripsBinaryAndText) {
  ScratchDir dir("file_round_trip");
  const Reconstruction rec = MakeSyntheticReconstruction(2, 5, 30);
  ASSERT_TRUE(WriteBinaryModel(rec, dir / "bin/0").ok());
  ASSERT_TRUE(WriteTextModel(rec, dir / "txt").ok());
  auto b = ReadBinaryModel(dir / "bin/0");
  auto t = ReadTextModel(dir / "txt");
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  EXPECT_EQ(*b, rec);
  EXPECT_EQ(*t, rec);
  // No temporaries left behind by the atomic writes.
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir / "bin/0")) {
    ++files;
    EXPECT_EQ(e.path().string().find(".tmp"), std::string::npos) << e.path();
  }
  EXPECT_EQ(files, 3);
}

TEST(ColmapModel, EmptyReconstructionRoundTrips) {
  ScratchDir dir("empty");
  Reconstruction rec;
  ASSERT_TRUE(WriteBinaryModel(rec, dir.path()).ok());
  auto b = ReadBinaryModel(dir.path());
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(*b, rec);
  EXPECT_EQ(std::filesystem::file_size(dir / "cameras.bin"), 8u);
}

// Every strict prefix of a valid file must be rejected with Corruption, never crash.
TEST(ColmapModel, EveryTruncationOfEveryBinaryFileIsCorruption) {
  const Reconstruction rec = MakeSyntheticReconstruction(2, 3, 8);
  const std::string files[3] = {SerializeCamerasBin(rec.cameras), SerializeImagesBin(rec.images),
                                SerializePoints3DBin(rec.points3d)};
  for (int f = 0; f < 3; ++f) {
    const std::string& bytes = files[f];
    for (size_t n = 0; n < bytes.size(); ++n) {
      Status s;
      if (f == 0) s = ParseCamerasBin(Bytes(bytes), n).status();
      if (f == 1) s = ParseImagesBin(Bytes(bytes), n).status();
      if (f == 2) s = ParsePoints3DBin(Bytes(bytes), n).status();
      ASSERT_EQ(s.code(), StatusCode::kCorruption) << "file " << f << " prefix " << n;
      ASSERT_FALSE(s.message().empty());
    }
  }
  EXPECT_EQ(ParseCamerasBin(nullptr, 0).status().code(), StatusCode::kCorruption);
}

TEST(ColmapModel, TrailingBytesAreCorruption) {
  const Reconstruction rec = MakeSyntheticReconstruction(1, 2, 3);
  std::string cams = SerializeCamerasBin(rec.cameras) + "x";
  auto s = ParseCamerasBin(Bytes(cams), cams.size()).status();
  EXPECT_EQ(s.code(), StatusCode::kCorruption);
  EXPECT_NE(s.message().find("trailing"), std::string::npos) << s.message();
  std::string pts = SerializePoints3DBin(rec.points3d) + std::string(8, '\0');
  EXPECT_EQ(ParsePoints3DBin(Bytes(pts), pts.size()).status().code(), StatusCode::kCorruption);
}

TEST(ColmapModel, HugeCountsAreRejectedWithoutAllocating) {
  // A count of 2^60 records in a 16-byte file: must fail fast on the bound check.
  for (int f = 0; f < 3; ++f) {
    std::string bytes;
    PutRaw<uint64_t>(&bytes, uint64_t{1} << 60);
    PutRaw<uint64_t>(&bytes, 0);
    Status s = f == 0   ? ParseCamerasBin(Bytes(bytes), bytes.size()).status()
               : f == 1 ? ParseImagesBin(Bytes(bytes), bytes.size()).status()
                        : ParsePoints3DBin(Bytes(bytes), bytes.size()).status();
    EXPECT_EQ(s.code(), StatusCode::kCorruption);
    EXPECT_NE(s.message().find("exceeds"), std::string::npos) << s.message();
  }
  // A huge per-image point count and a huge track length.
  std::string img;
  PutRaw<uint64_t>(&img, 1);
  PutRaw<uint32_t>(&img, 1);
  for (int k = 0; k < 7; ++k) PutRaw<double>(&img, 0.0);
  PutRaw<uint32_t>(&img, 1);
  img += std::string("a") + '\0';
  PutRaw<uint64_t>(&img, ~uint64_t{0});
  auto si = ParseImagesBin(Bytes(img), img.size()).status();
  EXPECT_EQ(si.code(), StatusCode::kCorruption);
  EXPECT_NE(si.message().find("point count"), std::string::npos) << si.message();

  std::string pt;
  PutRaw<uint64_t>(&pt, 1);
  PutRaw<uint64_t>(&pt, 1);
  for (int k = 0; k < 3; ++k) PutRaw<double>(&pt, 0.0);
  pt += std::string(3, '\x7f');
  PutRaw<double>(&pt, 0.5);
  PutRaw<uint64_t>(&pt, uint64_t{1} << 62);
  auto sp = ParsePoints3DBin(Bytes(pt), pt.size()).status();
  EXPECT_EQ(sp.code(), StatusCode::kCorruption);
  EXPECT_NE(sp.message().find("track length"), std::string::npos) << sp.message();
}

TEST(ColmapModel, MalformedBinaryRecordsAreCorruption) {
  // Unknown camera model id 11.
  std::string cam;
  PutRaw<uint64_t>(&cam, 1);
  PutRaw<uint32_t>(&cam, 1);
  PutRaw<int32_t>(&cam, 11);
  PutRaw<uint64_t>(&cam, 10);
  PutRaw<uint64_t>(&cam, 10);
  for (int k = 0; k < 12; ++k) PutRaw<double>(&cam, 1.0);
  auto s = ParseCamerasBin(Bytes(cam), cam.size()).status();
  EXPECT_EQ(s.code(), StatusCode::kCorruption);
  EXPECT_NE(s.message().find("unknown model id 11"), std::string::npos) << s.message();

  // Duplicate camera id.
  std::map<uint32_t, Camera> one;
  one[1] = Camera{1, CameraModelId::kSimplePinhole, 4, 4, {1, 2, 2}};
  std::string dup = SerializeCamerasBin(one);
  const std::string record = dup.substr(8);
  dup = dup.substr(0, 8) + record + record;
  dup[0] = 2;
  s = ParseCamerasBin(Bytes(dup), dup.size()).status();
  EXPECT_EQ(s.code(), StatusCode::kCorruption);
  EXPECT_NE(s.message().find("duplicate camera_id 1"), std::string::npos) << s.message();

  // Image name without '\0' up to the end of the file.
  std::string img;
  PutRaw<uint64_t>(&img, 1);
  PutRaw<uint32_t>(&img, 1);
  for (int k = 0; k < 7; ++k) PutRaw<double>(&img, 0.0);
  PutRaw<uint32_t>(&img, 1);
  img += std::string(40, 'n');
  s = ParseImagesBin(Bytes(img), img.size()).status();
  EXPECT_EQ(s.code(), StatusCode::kCorruption);
  EXPECT_NE(s.message().find("terminating"), std::string::npos) << s.message();

  // point3D_id -2 in images.bin, and a point3D_id above 2^63 in points3D.bin.
  Reconstruction rec = MakeSyntheticReconstruction(1, 2, 2);
  rec.images.begin()->second.points2d[0].point3d_id = -2;
  const std::string bad_img = SerializeImagesBin(rec.images);
  EXPECT_EQ(ParseImagesBin(Bytes(bad_img), bad_img.size()).status().code(),
            StatusCode::kCorruption);
  std::string pt;
  PutRaw<uint64_t>(&pt, 1);
  PutRaw<uint64_t>(&pt, ~uint64_t{0});
  for (int k = 0; k < 3; ++k) PutRaw<double>(&pt, 0.0);
  pt += std::string(3, '\0');
  PutRaw<double>(&pt, 0.5);
  PutRaw<uint64_t>(&pt, 0);
  s = ParsePoints3DBin(Bytes(pt), pt.size()).status();
  EXPECT_EQ(s.code(), StatusCode::kCorruption);
  EXPECT_NE(s.message().find("invalid point3D_id"), std::string::npos) << s.message();
}

// Random byte flips of valid files never crash (the fuzzer does this at scale; this keeps a
// deterministic sample in CI) and whatever parses re-serializes to bytes that parse back to the
// same value (ids may be reordered, so not necessarily to the input bytes).
TEST(ColmapModel, RandomMutationsNeverCrash) {
  const Reconstruction rec = MakeSyntheticReconstruction(2, 3, 10);
  const std::string files[3] = {SerializeCamerasBin(rec.cameras), SerializeImagesBin(rec.images),
                                SerializePoints3DBin(rec.points3d)};
  std::mt19937 rng(1234);
  int parsed = 0, rejected = 0;
  for (int iter = 0; iter < 3000; ++iter) {
    const int f = iter % 3;
    std::string bytes = files[f];
    const int flips = 1 + static_cast<int>(rng() % 4);
    for (int k = 0; k < flips; ++k) bytes[rng() % bytes.size()] = static_cast<char>(rng() & 255);
    if (f == 0) {
      auto r = ParseCamerasBin(Bytes(bytes), bytes.size());
      if (r.ok()) {
        const std::string again = SerializeCamerasBin(*r);
        auto r2 = ParseCamerasBin(Bytes(again), again.size());
        ASSERT_TRUE(r2.ok());
        EXPECT_EQ(SerializeCamerasBin(*r2), again);
      }
      (r.ok() ? parsed : rejected)++;
    } else if (f == 1) {
      auto r = ParseImagesBin(Bytes(bytes), bytes.size());
      if (r.ok()) {
        const std::string again = SerializeImagesBin(*r);
        auto r2 = ParseImagesBin(Bytes(again), again.size());
        ASSERT_TRUE(r2.ok());
        EXPECT_EQ(SerializeImagesBin(*r2), again);
      }
      (r.ok() ? parsed : rejected)++;
    } else {
      auto r = ParsePoints3DBin(Bytes(bytes), bytes.size());
      if (r.ok()) {
        const std::string again = SerializePoints3DBin(*r);
        auto r2 = ParsePoints3DBin(Bytes(again), again.size());
        ASSERT_TRUE(r2.ok());
        EXPECT_EQ(SerializePoints3DBin(*r2), again);
      }
      (r.ok() ? parsed : rejected)++;
    }
  }
  // Most flips hit doubles and still parse; count/id flips are rejected. Both must happen.
  EXPECT_GT(parsed, 0);
  EXPECT_GT(rejected, 0);
}

TEST(ColmapModel, MalformedTextIsCorruptionWithLineNumber) {
  struct Case {
    int file;  // 0 cameras, 1 images, 2 points
    std::string text;
    std::string expect;  // Substring of the message.
  };
  const Case cases[] = {
      {0, "# c\n1 OPENCV 10 10 1 2 3\n", "line 2"},
      {0, "1 NOPE 10 10 1 2 3\n", "unknown COLMAP camera model"},
      {0, "1 SIMPLE_PINHOLE 10 x 1 2 3\n", "WIDTH"},
      {0, "1 SIMPLE_PINHOLE 10 10 1 2 abc\n", "bad param"},
      {0, "1 SIMPLE_PINHOLE 10 10 1 2 3\n1 SIMPLE_PINHOLE 10 10 1 2 3\n", "duplicate"},
      {0, "-1 SIMPLE_PINHOLE 10 10 1 2 3\n", "CAMERA_ID"},
      {0, "4294967296 SIMPLE_PINHOLE 10 10 1 2 3\n", "CAMERA_ID"},
      {1, "1 1 0 0 0 0 0 0 1 a.png\n", "no POINTS2D line"},
      {1, "1 1 0 0 0 0 0 0 1\n\n", "10 fields"},
      {1, "1 1 0 0 0 0 0 0 1 a.png\n1 2\n", "triples"},
      {1, "1 1 0 0 0 0 0 0 1 a.png\n1 2 -7\n", "bad point 0"},
      {1, "1 1 0 0 0 0 0 0 1 a.png\n\n1 1 0 0 0 0 0 0 1 b.png\n\n", "duplicate"},
      {2, "1 0 0 0 1 2 3 0.5 1\n", "pairs"},
      {2, "1 0 0 0 1 2 256 0.5\n", "bad number"},
      {2, "-3 0 0 0 1 2 3 0.5\n", "bad number"},
      {2, "1 0 0 0 1 2 3 0.5 1 x\n", "track element"},
  };
  for (const Case& c : cases) {
    Status s = c.file == 0   ? ParseCamerasText(c.text).status()
               : c.file == 1 ? ParseImagesText(c.text).status()
                             : ParsePoints3DText(c.text).status();
    EXPECT_EQ(s.code(), StatusCode::kCorruption) << c.text;
    EXPECT_NE(s.message().find(c.expect), std::string::npos) << c.text << " -> " << s.message();
  }
}

TEST(ColmapModel, TextImageWithNoPointsKeepsItsEmptyLine) {
  std::map<uint32_t, Image> images;
  images[1].image_id = 1;
  images[1].camera_id = 1;
  images[1].name = "a.png";
  images[2].image_id = 2;
  images[2].camera_id = 1;
  images[2].name = "b.png";
  images[2].points2d.push_back({1.0, 2.0, -1});
  auto back = ParseImagesText(SerializeImagesText(images));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back, images);
}

TEST(ColmapModel, EveryTruncationOfTextFilesFailsCleanlyOrParsesAPrefix) {
  const Reconstruction rec = MakeSyntheticReconstruction(2, 3, 5);
  const std::string text = SerializeImagesText(rec.images);
  for (size_t n = 0; n < text.size(); ++n) {
    auto r = ParseImagesText(text.substr(0, n));
    if (r.ok()) {
      EXPECT_LE(r->size(), rec.images.size());
    }
  }
  // Cutting images.txt after an image line (its POINTS2D line missing) must be an error.
  const size_t cut = text.find(".png\n", text.find(".png\n") + 1);
  ASSERT_NE(cut, std::string::npos);
  EXPECT_FALSE(ParseImagesText(text.substr(0, cut + 4)).ok());
}

TEST(ColmapModel, ValidationCatchesDanglingReferences) {
  const Reconstruction good = MakeSyntheticReconstruction(2, 4, 12);
  ASSERT_TRUE(ValidateReconstruction(good).ok());
  {
    Reconstruction r = good;
    r.cameras.erase(r.cameras.begin());
    auto s = ValidateReconstruction(r);
    EXPECT_NE(s.message().find("missing camera"), std::string::npos) << s.message();
  }
  {
    Reconstruction r = good;
    r.cameras.begin()->second.params.pop_back();
    EXPECT_NE(ValidateReconstruction(r).message().find("params"), std::string::npos);
  }
  {
    Reconstruction r = good;
    r.points3d.erase(r.points3d.begin());
    EXPECT_NE(ValidateReconstruction(r).message().find("missing point3D"), std::string::npos);
  }
  {
    Reconstruction r = good;
    r.points3d.begin()->second.track[0].point2d_idx = 100000;
    EXPECT_NE(ValidateReconstruction(r).message().find("has only"), std::string::npos);
  }
  {
    Reconstruction r = good;
    r.points3d.begin()->second.track[0].image_id = 99999;
    EXPECT_NE(ValidateReconstruction(r).message().find("missing image"), std::string::npos);
  }
  {
    Reconstruction r = good;
    r.points3d.begin()->second.track.pop_back();
    EXPECT_NE(ValidateReconstruction(r).message().find("track length"), std::string::npos);
  }
  {
    Reconstruction r = good;
    r.points3d.begin()->second.track[0].point2d_idx = 0;  // An unobserved 2-D point.
    EXPECT_NE(ValidateReconstruction(r).message().find("refer back"), std::string::npos);
  }
}

TEST(ColmapModel, FileErrorsNameTheFile) {
  ScratchDir dir("file_errors");
  const Reconstruction rec = MakeSyntheticReconstruction(1, 3, 6);
  ASSERT_TRUE(WriteBinaryModel(rec, dir.path()).ok());
  // Missing file.
  std::filesystem::remove(dir / "points3D.bin");
  auto missing = ReadBinaryModel(dir.path());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("points3D.bin"), std::string::npos);
  // Truncated file on disk.
  ASSERT_TRUE(WriteBinaryModel(rec, dir.path()).ok());
  const std::string images = *ReadFileToString(dir / "images.bin");
  ASSERT_TRUE(WriteFileAtomically(dir / "images.bin", images.substr(0, images.size() / 2)).ok());
  auto truncated = ReadBinaryModel(dir.path());
  EXPECT_EQ(truncated.status().code(), StatusCode::kCorruption);
  EXPECT_NE(truncated.status().message().find(dir / "images.bin"), std::string::npos)
      << truncated.status().message();
  // Files that parse but disagree (points from another model).
  ASSERT_TRUE(WriteFileAtomically(dir / "images.bin", images).ok());
  const Reconstruction other = MakeSyntheticReconstruction(1, 3, 9, /*seed=*/99);
  ASSERT_TRUE(WriteFileAtomically(dir / "points3D.bin", SerializePoints3DBin(other.points3d)).ok());
  EXPECT_EQ(ReadBinaryModel(dir.path()).status().code(), StatusCode::kCorruption);
  // Text reader: error names file and line.
  ASSERT_TRUE(WriteTextModel(rec, dir / "txt").ok());
  ASSERT_TRUE(WriteFileAtomically(dir / "txt/cameras.txt", "# x\n1 OPENCV 1 1 1\n").ok());
  auto bad_text = ReadTextModel(dir / "txt");
  EXPECT_EQ(bad_text.status().code(), StatusCode::kCorruption);
  EXPECT_NE(bad_text.status().message().find("cameras.txt line 2"), std::string::npos)
      << bad_text.status().message();
}

TEST(ColmapModel, WritersRejectUnwritableModels) {
  ScratchDir dir("unwritable");
  Reconstruction rec = MakeSyntheticReconstruction(1, 2, 2);
  rec.images.begin()->second.name = "with space.png";
  EXPECT_TRUE(WriteBinaryModel(rec, dir / "b").ok());  // Binary holds any name without '\0'.
  Status s = WriteTextModel(rec, dir / "t");
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("whitespace"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(dir / "t/cameras.txt"));  // Nothing written.
  rec.images.begin()->second.name = std::string("a\0b", 3);
  EXPECT_EQ(WriteBinaryModel(rec, dir / "c").code(), StatusCode::kInvalidArgument);
  Reconstruction broken = MakeSyntheticReconstruction(1, 2, 2);
  broken.cameras.clear();
  EXPECT_EQ(WriteBinaryModel(broken, dir / "d").code(), StatusCode::kInvalidArgument);
  EXPECT_FALSE(std::filesystem::exists(dir / "d/cameras.bin"));
}

TEST(ColmapModel, HelpersComputeCentreErrorAndCounts) {
  // A camera at world (1, 2, 3) rotated 90 degrees about z: q = (cos 45, 0, 0, sin 45).
  Image img;
  const double h = std::sqrt(0.5);
  img.qvec = {h, 0.0, 0.0, h};
  const std::array<double, 9> r = RotationMatrixFromQuaternion(img.qvec);
  EXPECT_NEAR(r[0], 0.0, 1e-15);
  EXPECT_NEAR(r[1], -1.0, 1e-15);
  EXPECT_NEAR(r[3], 1.0, 1e-15);
  EXPECT_NEAR(r[8], 1.0, 1e-15);
  const std::array<double, 3> c = {1.0, 2.0, 3.0};
  // t = -R c
  for (int i = 0; i < 3; ++i)
    img.tvec[i] = -(r[3 * i] * c[0] + r[3 * i + 1] * c[1] + r[3 * i + 2] * c[2]);
  const std::array<double, 3> centre = ImageCentre(img);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(centre[i], c[i], 1e-12);
  // A non-unit quaternion is normalized first.
  img.qvec = {2 * h, 0.0, 0.0, 2 * h};
  EXPECT_NEAR(RotationMatrixFromQuaternion(img.qvec)[1], -1.0, 1e-15);

  Reconstruction rec = MakeSyntheticReconstruction(1, 3, 4);
  size_t obs = 0;
  const double errors[4] = {0.5, -1.0, 1.5, 2.5};  // -1: unknown, left out of the mean.
  int k = 0;
  for (auto& [id, p] : rec.points3d) {
    p.error = errors[k++];
    obs += p.track.size();
  }
  EXPECT_DOUBLE_EQ(MeanReprojectionError(rec), 1.5);
  EXPECT_EQ(NumRegisteredImages(rec), 3u);
  EXPECT_EQ(NumObservations(rec), obs);
  EXPECT_DOUBLE_EQ(MeanTrackLength(rec), static_cast<double>(obs) / 4.0);
  EXPECT_EQ(MeanReprojectionError(Reconstruction{}), 0.0);
  EXPECT_EQ(MeanTrackLength(Reconstruction{}), 0.0);
}

}  // namespace
}  // namespace helimap::colmap
