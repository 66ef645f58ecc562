// Compatibility with the real COLMAP 3.8: models we write are read by `colmap model_converter`,
// and what it writes back (text and binary) reads as the same reconstruction.
#include <gtest/gtest.h>

#include <filesystem>

#include "base/file_util.h"
#include "colmap_io/model.h"
#include "tests/colmap_io/test_util.h"
#include "tests/skip_or_fail.h"

namespace helimap::colmap {
namespace {

using testing::FindColmap;
using testing::MakeSyntheticReconstruction;
using testing::RunColmap;
using testing::ScratchDir;
using testing::Tail;

// COLMAP re-normalizes quaternions when it reads a model, which may change their last bit, so
// quaternions compare to 1e-15; everything else must be exact.
void ExpectSameReconstruction(const Reconstruction& a, const Reconstruction& b) {
  EXPECT_EQ(a.cameras, b.cameras);
  EXPECT_EQ(a.points3d, b.points3d);
  ASSERT_EQ(a.images.size(), b.images.size());
  for (const auto& [id, ia] : a.images) {
    auto it = b.images.find(id);
    ASSERT_NE(it, b.images.end()) << "image " << id;
    const Image& ib = it->second;
    EXPECT_EQ(ia.name, ib.name);
    EXPECT_EQ(ia.camera_id, ib.camera_id);
    EXPECT_EQ(ia.tvec, ib.tvec) << "image " << id;
    EXPECT_EQ(ia.points2d, ib.points2d) << "image " << id;
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(ia.qvec[k], ib.qvec[k], 1e-15) << "image " << id;
  }
}

class ColmapModelConverter : public ::testing::Test {
 protected:
  void SetUp() override {
    colmap_ = FindColmap();
    if (colmap_.empty()) {
      HELIMAP_SKIP_OR_FAIL(
          "colmap binary not found (PATH or $COLMAP_EXECUTABLE): skipping the model_converter "
          "round trip");
    }
  }
  // Runs model_converter; returns false (with the log in the failure message) on error.
  void Convert(const std::string& in, const std::string& out, const std::string& type,
               const ScratchDir& dir) {
    ASSERT_TRUE(CreateDirectories(out).ok());
    const std::string log = dir / ("convert_" + type + ".log");
    const int rc = RunColmap(colmap_,
                             "model_converter --input_path '" + in + "' --output_path '" + out +
                                 "' --output_type " + type,
                             log);
    ASSERT_EQ(rc, 0) << "colmap model_converter failed:\n" << Tail(log);
  }
  std::string colmap_;
};

TEST_F(ColmapModelConverter, BinaryWeWriteRoundTripsThroughColmapText) {
  ScratchDir dir("converter_bin");
  const Reconstruction rec = MakeSyntheticReconstruction(4, 8, 120);
  ASSERT_TRUE(WriteBinaryModel(rec, dir / "ours_bin").ok());
  Convert(dir / "ours_bin", dir / "colmap_txt", "TXT", dir);
  auto txt = ReadTextModel(dir / "colmap_txt");
  ASSERT_TRUE(txt.ok()) << txt.status().ToString();
  ExpectSameReconstruction(rec, *txt);
  // And back to binary with COLMAP: still the same model.
  Convert(dir / "colmap_txt", dir / "colmap_bin", "BIN", dir);
  auto bin = ReadBinaryModel(dir / "colmap_bin");
  ASSERT_TRUE(bin.ok()) << bin.status().ToString();
  ExpectSameReconstruction(rec, *bin);
  // COLMAP's cameras.bin for the same cameras has the same size as ours (same layout).
  EXPECT_EQ(std::filesystem::file_size(dir / "colmap_bin/cameras.bin"),
            std::filesystem::file_size(dir / "ours_bin/cameras.bin"));
  EXPECT_EQ(std::filesystem::file_size(dir / "colmap_bin/images.bin"),
            std::filesystem::file_size(dir / "ours_bin/images.bin"));
  EXPECT_EQ(std::filesystem::file_size(dir / "colmap_bin/points3D.bin"),
            std::filesystem::file_size(dir / "ours_bin/points3D.bin"));
}

TEST_F(ColmapModelConverter, TextWeWriteRoundTripsThroughColmapBinary) {
  ScratchDir dir("converter_txt");
  const Reconstruction rec = MakeSyntheticReconstruction(3, 6, 90, /*seed=*/21);
  ASSERT_TRUE(WriteTextModel(rec, dir / "ours_txt").ok());
  Convert(dir / "ours_txt", dir / "colmap_bin", "BIN", dir);
  auto bin = ReadBinaryModel(dir / "colmap_bin");
  ASSERT_TRUE(bin.ok()) << bin.status().ToString();
  ExpectSameReconstruction(rec, *bin);
  // COLMAP's text output of that model parses to the same model too.
  Convert(dir / "colmap_bin", dir / "colmap_txt", "TXT", dir);
  auto txt = ReadTextModel(dir / "colmap_txt");
  ASSERT_TRUE(txt.ok()) << txt.status().ToString();
  ExpectSameReconstruction(rec, *txt);
}

}  // namespace
}  // namespace helimap::colmap
