// Round trip, reproducibility, validation and lazy views of the .hmap writer and reader.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <set>
#include <string>

#include "base/checksum.h"
#include "base/file_util.h"
#include "featuredb/format.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "test_package.h"

namespace helimap {
namespace featuredb {
namespace {

using testing::MakeTestPackage;

WriteOptions FixedOptions() {
  WriteOptions o;
  o.package_id = "0123456789abcdef0123456789abcdef";
  o.creation_time_unix_s = 1712345678;
  return o;
}

std::string TempPath(const std::string& name) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("featuredb_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}

TEST(Featuredb, DefaultOptionsPassCheck) {
  EXPECT_TRUE(WriteOptions().Check().ok());
  EXPECT_TRUE(PackageReader::Options().Check().ok());
  EXPECT_TRUE(GeoFrame().Check().ok());
  WriteOptions bad;
  bad.package_id = "XYZ";
  EXPECT_EQ(bad.Check().code(), StatusCode::kInvalidArgument);
}

TEST(Featuredb, FeatureConfigCheckNamesTheField) {
  FeatureConfig c;
  c.extractor = "ORB";
  c.descriptor_type = DescriptorType::kBinary;
  c.descriptor_dim = 250;
  Status s = c.Check();
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("descriptor_dim"), std::string::npos) << s.ToString();
  c.descriptor_dim = 256;
  EXPECT_TRUE(c.Check().ok());
  EXPECT_EQ(c.DescriptorBytes(), 32u);
  c.SetParameter("n", "1");
  c.SetParameter("n", "2");
  ASSERT_NE(c.FindParameter("n"), nullptr);
  EXPECT_EQ(*c.FindParameter("n"), "2");
  EXPECT_EQ(c.parameters.size(), 1u);
  c.parameters.push_back({"n", "3"});
  EXPECT_FALSE(c.Check().ok());
}

TEST(Featuredb, CameraCentreIsMinusRTransposeT) {
  // A camera 90 degrees about z (q = (cos 45, 0, 0, sin 45)) at map point c: t = -R c.
  MapImage im;
  const double h = std::sqrt(0.5);
  im.cam_from_map_q = {h, 0, 0, h};  // R maps x -> y, y -> -x.
  const std::array<double, 3> c = {1.0, 2.0, 3.0};
  im.cam_from_map_t = {-(-c[1]), -(c[0]), -c[2]};  // R c = (-2, 1, 3).
  const auto got = CameraCentre(im);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(got[k], c[k], 1e-12) << k;
  // The quaternion is normalized: a scaled one gives the same centre.
  im.cam_from_map_q = {2 * h, 0, 0, 2 * h};
  const auto scaled = CameraCentre(im);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(scaled[k], c[k], 1e-12) << k;
}

TEST(Featuredb, CameraModelsUseColmapNumbering) {
  EXPECT_EQ(static_cast<int>(CameraModel::kOpenCV), 4);
  EXPECT_STREQ(CameraModelName(CameraModel::kSimpleRadial), "SIMPLE_RADIAL");
  EXPECT_EQ(CameraModelNumParams(CameraModel::kRadial), 5);
  auto m = CameraModelFromName("FULL_OPENCV");
  ASSERT_TRUE(m.ok());
  EXPECT_EQ(*m, CameraModel::kFullOpenCV);
  EXPECT_FALSE(CameraModelFromName("FOO").ok());
  EXPECT_DOUBLE_EQ(Ellipsoid::Mars().a_m, 3396190.0);
}

TEST(Featuredb, RoundTripEqualsFieldByField) {
  const MapPackage in = MakeTestPackage();
  const std::string path = TempPath("roundtrip.hmap");
  auto summary = WritePackage(in, path, FixedOptions());
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  EXPECT_EQ(summary->package_id, FixedOptions().package_id);
  auto reader = PackageReader::Open(path);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  EXPECT_EQ(reader->file_size(), summary->file_size);
  EXPECT_TRUE(reader->VerifyAll().ok()) << reader->VerifyAll().ToString();
  auto out = reader->ReadAll();
  ASSERT_TRUE(out.ok()) << out.status().ToString();

  MapPackage expected = in;
  expected.metadata.package_id = FixedOptions().package_id;
  expected.metadata.creation_time_unix_s = FixedOptions().creation_time_unix_s;
  EXPECT_EQ(out->metadata, expected.metadata);
  EXPECT_EQ(out->feature_config, expected.feature_config);
  EXPECT_EQ(out->geo_frame, expected.geo_frame);
  EXPECT_EQ(out->cameras, expected.cameras);
  ASSERT_EQ(out->images.size(), expected.images.size());
  for (size_t i = 0; i < expected.images.size(); ++i) {
    EXPECT_EQ(out->images[i], expected.images[i]) << "image " << i;
  }
  EXPECT_FALSE(out->images[1].capture_time_s.has_value());
  EXPECT_FALSE(out->images[1].gps_prior.has_value());
  ASSERT_EQ(out->landmarks.size(), expected.landmarks.size());
  for (size_t i = 0; i < expected.landmarks.size(); ++i) {
    EXPECT_EQ(out->landmarks[i], expected.landmarks[i]) << "landmark " << i;
  }
  EXPECT_EQ(out->tile_grid, expected.tile_grid);
  EXPECT_EQ(out->tiles, expected.tiles);
  ASSERT_TRUE(out->elevation.has_value());
  EXPECT_TRUE(std::isnan(out->elevation->heights_m[5]));
  EXPECT_EQ(out->elevation, expected.elevation);
  EXPECT_EQ(*out, expected);

  // Writing what was read gives the same bytes.
  WriteOptions keep;
  keep.fresh_package_id = false;
  keep.creation_time_unix_s = out->metadata.creation_time_unix_s;
  auto again = SerializePackage(*out, keep);
  ASSERT_TRUE(again.ok());
  auto original = ReadFileToString(path);
  ASSERT_TRUE(original.ok());
  EXPECT_TRUE(*again == *original);
}

TEST(Featuredb, SameInputGivesIdenticalBytes) {
  const MapPackage in = MakeTestPackage(4, 9, 5);
  const std::string a = TempPath("a.hmap"), b = TempPath("b.hmap");
  ASSERT_TRUE(WritePackage(in, a, FixedOptions()).ok());
  ASSERT_TRUE(WritePackage(MakeTestPackage(4, 9, 5), b, FixedOptions()).ok());
  auto bytes_a = ReadFileToString(a), bytes_b = ReadFileToString(b);
  ASSERT_TRUE(bytes_a.ok() && bytes_b.ok());
  EXPECT_EQ(*bytes_a, *bytes_b);
  auto mem = SerializePackage(in, FixedOptions());
  ASSERT_TRUE(mem.ok());
  EXPECT_EQ(*mem, *bytes_a);
  // Without fixed options the id differs (fresh), so the bytes differ.
  auto fresh1 = SerializePackage(in), fresh2 = SerializePackage(in);
  ASSERT_TRUE(fresh1.ok() && fresh2.ok());
  EXPECT_NE(*fresh1, *fresh2);
}

TEST(Featuredb, SectionsAreAlignedAndNamed) {
  auto bytes = SerializePackage(MakeTestPackage(), FixedOptions());
  ASSERT_TRUE(bytes.ok());
  auto reader = PackageReader::OpenBuffer(*bytes, "mem.hmap", PackageReader::Options());
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  std::set<std::string> names;
  for (const SectionInfo& s : reader->sections()) {
    EXPECT_EQ(s.offset % format::kSectionAlign, 0u) << s.name;
    names.insert(s.name);
  }
  for (const char* n : {"META", "CAMS", "IMGS", "STRS", "KPTS", "KDSC", "LMKS", "TRCK", "LDSC",
                        "TILE", "TIDX", "TBLB", "ELEV"}) {
    EXPECT_EQ(names.count(n), 1u) << n;
  }
}

TEST(Featuredb, LazyViewsPointIntoTheMapping) {
  const MapPackage in = MakeTestPackage(3, 6, 4);
  const std::string path = TempPath("views.hmap");
  ASSERT_TRUE(WritePackage(in, path, FixedOptions()).ok());
  auto reader = PackageReader::Open(path);
  ASSERT_TRUE(reader.ok());
  EXPECT_EQ(reader->num_images(), 3u);
  EXPECT_EQ(reader->num_keypoints(), 18u);
  EXPECT_EQ(reader->num_landmarks(), 4u);
  EXPECT_EQ(reader->num_tiles(), 3u);
  EXPECT_EQ(reader->feature_config(), in.feature_config);
  EXPECT_FALSE(reader->extent().empty());

  auto lm = reader->Landmarks();
  ASSERT_TRUE(lm.ok());
  ASSERT_EQ(lm->size(), 4u);
  EXPECT_EQ((*lm)[2].landmark_id, in.landmarks[2].landmark_id);
  EXPECT_EQ((*lm)[2].position[1], in.landmarks[2].position[1]);
  auto rows = reader->LandmarkDescriptors();
  ASSERT_TRUE(rows.ok());
  EXPECT_EQ(rows->row_bytes, 32u);
  EXPECT_EQ(0, std::memcmp(rows->Row(3), in.landmarks[3].descriptor.data(), 32));
  // Rows are contiguous: row i+1 follows row i.
  EXPECT_EQ(rows->Row(1), rows->Row(0) + 32);
  auto track = reader->LandmarkTrack(1);
  ASSERT_TRUE(track.ok());
  ASSERT_EQ(track->size(), in.landmarks[1].track.size());
  EXPECT_EQ((*track)[2], in.landmarks[1].track[2]);

  auto image = reader->Image(2);
  ASSERT_TRUE(image.ok());
  EXPECT_EQ(image->name, "img_2.png");
  EXPECT_EQ(image->record->image_id, 12u);
  ASSERT_EQ(image->keypoints.size(), 6u);
  EXPECT_EQ(image->keypoints[4], in.images[2].keypoints[4]);
  EXPECT_EQ(0, std::memcmp(image->descriptors.data, in.images[2].descriptors.data(),
                           in.images[2].descriptors.size()));

  auto tile = reader->Tile(2);
  ASSERT_TRUE(tile.ok());
  EXPECT_EQ(tile->col, in.tiles[2].col);
  EXPECT_EQ(tile->row, in.tiles[2].row);
  EXPECT_EQ(tile->index_kind, "flann_kdtree");
  EXPECT_EQ(tile->index_blob.size(), in.tiles[2].index_blob.size());
  EXPECT_EQ(reinterpret_cast<uintptr_t>(tile->index_blob.data()) % 64, 0u);
  EXPECT_EQ(tile->map_from_pixel, in.tiles[2].map_from_pixel);

  EXPECT_EQ(reader->Image(3).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(reader->Tile(3).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(reader->LandmarkTrack(4).status().code(), StatusCode::kNotFound);

  // Views stay valid after the reader is moved.
  PackageReader moved = std::move(*reader);
  EXPECT_EQ(image->keypoints[4], in.images[2].keypoints[4]);
  EXPECT_EQ(moved.num_images(), 3u);
}

TEST(Featuredb, UntiledPackageGetsOneTile) {
  MapPackage in = MakeTestPackage();
  in.tiles.clear();
  in.elevation.reset();
  in.geo_frame = GeoFrame();
  auto bytes = SerializePackage(in, FixedOptions());
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  auto reader = PackageReader::OpenBuffer(*bytes, "mem", PackageReader::Options());
  ASSERT_TRUE(reader.ok());
  EXPECT_FALSE(reader->has_elevation());
  EXPECT_FALSE(reader->geo_frame().has_geo);
  EXPECT_EQ(reader->Elevation().status().code(), StatusCode::kNotFound);
  ASSERT_EQ(reader->num_tiles(), 1u);
  auto tile = reader->Tile(0);
  ASSERT_TRUE(tile.ok());
  EXPECT_EQ(tile->landmark_indices.size(), in.landmarks.size());
  EXPECT_EQ(tile->image_ids.size(), in.images.size());
  EXPECT_EQ(reader->tile_grid().num_cols, 1u);
  // Every landmark lies inside the single tile's cell.
  const TileGrid& g = reader->tile_grid();
  for (const Landmark& l : in.landmarks) {
    EXPECT_GE(l.position[0], g.origin_x_m);
    EXPECT_LT(l.position[0], g.origin_x_m + g.tile_size_x_m);
    EXPECT_GE(l.position[1], g.origin_y_m);
    EXPECT_LT(l.position[1], g.origin_y_m + g.tile_size_y_m);
  }
  EXPECT_TRUE(reader->VerifyAll().ok()) << reader->VerifyAll().ToString();
}

TEST(Featuredb, EmptyPackageRoundTrips) {
  MapPackage in;
  in.feature_config.extractor = "ORB";
  in.feature_config.descriptor_type = DescriptorType::kBinary;
  in.feature_config.descriptor_dim = 256;
  WriteOptions o = FixedOptions();
  o.add_single_tile_if_untiled = false;
  auto bytes = SerializePackage(in, o);
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  auto reader = PackageReader::OpenBuffer(*bytes, "mem", PackageReader::Options());
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  EXPECT_TRUE(reader->extent().empty());
  EXPECT_TRUE(reader->VerifyAll().ok()) << reader->VerifyAll().ToString();
  auto out = reader->ReadAll();
  ASSERT_TRUE(out.ok());
  in.metadata.package_id = o.package_id;
  in.metadata.creation_time_unix_s = o.creation_time_unix_s;
  EXPECT_EQ(*out, in);
}

// Each broken package is rejected with InvalidArgument and a message naming the element.
TEST(Featuredb, ValidationRejectsInconsistentPackages) {
  struct Case {
    const char* expect;
    void (*mutate)(MapPackage*);
  };
  const Case cases[] = {
      {"unknown camera id", [](MapPackage* p) { p->images[0].camera_id = 99; }},
      {"duplicate image id", [](MapPackage* p) { p->images[1].image_id = p->images[0].image_id; }},
      {"descriptor bytes", [](MapPackage* p) { p->images[0].descriptors.pop_back(); }},
      {"unknown landmark", [](MapPackage* p) { p->images[0].keypoints[5].landmark_id = 5; }},
      {"track refers to keypoint",
       [](MapPackage* p) { p->landmarks[0].track[0].keypoint_index = 60; }},
      {"another landmark", [](MapPackage* p) { p->landmarks[0].track[0].keypoint_index = 5; }},
      {"descriptor has", [](MapPackage* p) { p->landmarks[1].descriptor.clear(); }},
      {"unit quaternion",
       [](MapPackage* p) {
         p->images[2].cam_from_map_q = {2, 0, 0, 0};
       }},
      {"parameters", [](MapPackage* p) { p->cameras[0].params.pop_back(); }},
      {"outside the grid", [](MapPackage* p) { p->tiles[0].col = 2; }},
      {"duplicate grid cell", [](MapPackage* p) { p->tiles[1] = p->tiles[0]; }},
      {"landmark index", [](MapPackage* p) { p->tiles[0].landmark_indices.push_back(4); }},
      {"longer than 23", [](MapPackage* p) { p->tiles[0].index_kind = std::string(24, 'x'); }},
      {"heights", [](MapPackage* p) { p->elevation->heights_m.pop_back(); }},
      {"enu_from_map_scale", [](MapPackage* p) { p->geo_frame.enu_from_map_scale = 0; }},
      {"extractor", [](MapPackage* p) { p->feature_config.extractor.clear(); }},
  };
  for (const Case& c : cases) {
    MapPackage p = MakeTestPackage();
    ASSERT_TRUE(ValidatePackage(p).ok());
    c.mutate(&p);
    Status s = ValidatePackage(p);
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << c.expect;
    EXPECT_NE(s.message().find(c.expect), std::string::npos) << s.ToString();
    // The writer refuses it too and leaves nothing behind.
    const std::string path = TempPath("invalid.hmap");
    std::filesystem::remove(path);
    EXPECT_FALSE(WritePackage(p, path, FixedOptions()).ok());
    EXPECT_FALSE(std::filesystem::exists(path));
  }
}

TEST(Featuredb, OpenRejectsNonPackages) {
  EXPECT_EQ(PackageReader::Open(TempPath("does_not_exist.hmap")).status().code(),
            StatusCode::kNotFound);
  const std::string path = TempPath("text.hmap");
  ASSERT_TRUE(WriteFileAtomically(path, std::string(300, 'x')).ok());
  auto r = PackageReader::Open(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kCorruption);
  EXPECT_NE(r.status().message().find("magic"), std::string::npos) << r.status().ToString();
  EXPECT_NE(r.status().message().find(path), std::string::npos);
}

TEST(Featuredb, NewerMajorVersionIsUnsupported) {
  auto bytes = SerializePackage(MakeTestPackage(), FixedOptions());
  ASSERT_TRUE(bytes.ok());
  format::FileHeader h;
  std::memcpy(&h, bytes->data(), sizeof(h));
  h.version_major = 2;
  h.header_checksum = Xxh3_64(&h, offsetof(format::FileHeader, header_checksum));
  std::memcpy(bytes->data(), &h, sizeof(h));
  auto r = PackageReader::OpenBuffer(*bytes, "v2.hmap", PackageReader::Options());
  EXPECT_EQ(r.status().code(), StatusCode::kUnsupported) << r.status().ToString();
}

}  // namespace
}  // namespace featuredb
}  // namespace helimap
